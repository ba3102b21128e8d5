"""Regenerate the README's parameter tables from the core's parameter dataclasses.

    python scripts/make_docs.py          # rewrite README.md between the markers
    python scripts/make_docs.py --check  # exit 1 if README.md is out of date

The tables are written between ``<!-- params:foil -->`` / ``<!-- params:rays -->`` and
``<!-- /params -->`` so names, defaults, limits and descriptions come from one place.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import re
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from ffmg_addon.foil.params import FoilParams  # noqa: E402
from ffmg_addon.optics.params import RayParams, WaveParams  # noqa: E402

README = os.path.join(ROOT, "README.md")

# How the paper's Results section writes each name (where it differs from ours).
PAPER_NAMES = {
    "pr_in": "PR_in",
    "pr_out": "PR_out",
    "pressure_mode": "Pressure force mode",
    "max_nn_snapping_iterations": "max_NNsnapping_iterations",
    "m_tol": "mTol",
    "smoothing_iterations": "smoothingIterations",
    "smoothing_tol": "smoothingTol",
}
PAPER_FIELDS = {
    "subdivision_level",
    "pr_in",
    "pr_out",
    "pressure_scaling_factor",
    "pressure_mode",
    "pressure_increment",
    "snapping_tolerance",
    "max_nn_snapping_iterations",
    "deformation_tolerance",
    "m_tol",
    "deformation_max_iterations",
    "dt",
    "smoothing_iterations",
    "smoothing_tol",
    "damping_factor",
    "apply_snapping",
    "stiffness",
    "strain_factor",
    "max_strain",
    "distance_factor_strength",
}


def _fmt(value) -> str:
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, int):
        return f"{value:,}"
    return f"`{value}`"


def _range(meta) -> str:
    if "items" in meta:
        return ", ".join(f"`{i[0]}`" for i in meta["items"])
    lo, hi = meta.get("min"), meta.get("max")
    if lo is None and hi is None:
        return ""
    return f"{_fmt(lo) if lo is not None else '−∞'} … {_fmt(hi) if hi is not None else '∞'}"


def table(cls, with_paper: bool) -> str:
    head = (
        "| `scene.ffmg.` | paper | default | range | meaning |"
        if with_paper
        else "| `scene.ffmg.` | default | range | meaning |"
    )
    rule = "|---|---|---|---|---|" if with_paper else "|---|---|---|---|"
    rows = [head, rule]
    for f in dataclasses.fields(cls):
        meta = dict(f.metadata)
        desc = meta["description"].replace("|", "\\|")
        cells = [f"`{f.name}`"]
        if with_paper:
            cells.append(PAPER_NAMES.get(f.name, f.name) if f.name in PAPER_FIELDS else "— (ours)")
        cells += [_fmt(f.default), _range(meta), desc]
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


def render(text: str) -> str:
    for key, cls, paper in (("foil", FoilParams, True), ("rays", RayParams, False), ("wave", WaveParams, False)):
        pattern = re.compile(rf"(<!-- params:{key} -->\n).*?(<!-- /params -->)", re.S)
        if not pattern.search(text):
            raise SystemExit(f"README.md has no <!-- params:{key} --> … <!-- /params --> block")
        text = pattern.sub(lambda m, c=cls, p=paper: m.group(1) + table(c, p) + "\n" + m.group(2), text)
    return text


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true")
    args = parser.parse_args()
    with open(README, encoding="utf-8") as fh:
        text = fh.read()
    new = render(text)
    if args.check:
        if new != text:
            print("README.md parameter tables are out of date: run python scripts/make_docs.py", file=sys.stderr)
            return 1
        return 0
    with open(README, "w", encoding="utf-8") as fh:
        fh.write(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
