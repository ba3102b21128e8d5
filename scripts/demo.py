"""The main job, headless: the paper's spherical mirror and its scene, saved to out/.

    python scripts/demo.py --out out

Writes out/ffmg_demo.blend and out/summary.json, printing a line per stage.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import bpy  # noqa: E402
from session import extension_from_source  # noqa: E402

# The demo's mirror: a fast sphere (f/0.67) so spherical aberration shapes a clear focal body.
RADIUS_OF_CURVATURE = 2.0
APERTURE = 1.5


def stage(name: str, t0: float) -> None:
    print(f"[demo {time.perf_counter() - t0:7.2f} s] {name}", flush=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="out")
    args = parser.parse_args()
    out = os.path.abspath(args.out)
    try:
        os.makedirs(out, exist_ok=True)
    except OSError as err:
        print(f"demo: cannot create the output folder {out}: {err}", file=sys.stderr)
        return 1
    t0 = time.perf_counter()
    summary = {"mirror": {}, "timings_s": {}}
    with extension_from_source():
        bpy.ops.wm.read_homefile(use_factory_startup=True, use_empty=True)
        stage("empty scene", t0)
        t = time.perf_counter()
        bpy.ops.ffmg.add_mirror(
            shape="SPHERICAL", radius_of_curvature=RADIUS_OF_CURVATURE, aperture=APERTURE, resolution=48
        )
        mirror = bpy.context.active_object
        summary["mirror"] = {
            **mirror["ffmg_mirror"].to_dict(),
            "name": mirror.name,
            "vertices": len(mirror.data.vertices),
        }
        summary["timings_s"]["mirror"] = time.perf_counter() - t
        stage(f"spherical mirror R={RADIUS_OF_CURVATURE} D={APERTURE}: {len(mirror.data.vertices)} vertices", t0)

        blend = os.path.join(out, "ffmg_demo.blend")
        bpy.ops.wm.save_as_mainfile(filepath=blend)
        stage(f"saved {blend}", t0)
    summary["timings_s"]["total"] = time.perf_counter() - t0
    with open(os.path.join(out, "summary.json"), "w", encoding="utf-8") as fh:
        json.dump(summary, fh, indent=2)
    stage(f"wrote {os.path.join(out, 'summary.json')}", t0)
    return 0


if __name__ == "__main__":
    sys.exit(main())
