"""The user's guide stays true: its parameter tables match the core's parameter dataclasses,
and the shipped paper preset holds the paper's values."""

import dataclasses
import os
import subprocess
import sys

from ffmg_addon.foil.params import FoilParams

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_readme_parameter_tables_are_up_to_date():
    out = subprocess.run(
        [sys.executable, os.path.join(ROOT, "scripts", "make_docs.py"), "--check"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr


def test_every_setting_is_in_the_readme():
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as fh:
        text = fh.read()
    for f in dataclasses.fields(FoilParams):
        assert f"`{f.name}`" in text, f.name


def test_shipped_paper_preset_sets_every_foil_field_to_its_default():
    path = os.path.join(ROOT, "panels", "presets", "foil", "Paper (Moriya 2025).py")
    with open(path, encoding="utf-8") as fh:
        lines = [line.strip() for line in fh if "scene.ffmg." in line]
    values = {}
    for line in lines:
        lhs, rhs = line.split("=", 1)
        values[lhs.strip().rsplit(".", 1)[-1]] = eval(rhs.strip())  # literals written by make_presets.py
    expected = {f.name: f.default for f in dataclasses.fields(FoilParams)}
    expected["membrane"] = "EDGE_SPRINGS"  # the paper's model, whatever the default membrane
    assert values == expected
