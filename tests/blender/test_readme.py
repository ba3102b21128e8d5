"""Every Python snippet of the README runs as written (issue 16: the first one failed with the
provided .venv, "could not find operator ffmg.add_mirror").

Each ```python block is run by this interpreter (the bpy module's Python, as the project's .venv
is) in a fresh process from the repository's root, with the extension importable as ``ffmg`` the
way ``make venv`` makes it (a folder holding an ``ffmg`` link to the source tree on the path).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys

import bpy
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
README = os.path.join(ROOT, "README.md")


def snippets():
    with open(README, encoding="utf-8") as fh:
        text = fh.read()
    return re.findall(r"^```python\n(.*?)^```", text, flags=re.S | re.M)


def test_the_readme_has_python_snippets():
    assert len(snippets()) >= 2


def test_make_venv_makes_the_extension_importable():
    """In the project's .venv (what the README tells a user to run), ``import ffmg`` finds this tree."""
    if os.path.realpath(sys.prefix) != os.path.realpath(os.path.join(ROOT, ".venv")):
        pytest.skip("not the project's .venv")
    out = subprocess.run(
        [
            sys.executable,
            "-c",
            "import importlib.util, os; print(os.path.realpath(importlib.util.find_spec('ffmg').origin))",
        ],
        capture_output=True,
        text=True,
        cwd="/",
        timeout=120,
    )
    assert out.stdout.strip() == os.path.realpath(os.path.join(ROOT, "__init__.py")), out.stderr


@pytest.mark.skipif(bool(bpy.app.binary_path), reason="inside a Blender binary: the snippets are for the bpy module")
@pytest.mark.skipif(os.environ.get("FFMG_TEST_MODE") == "installed", reason="the snippets load the source tree")
@pytest.mark.parametrize("index", range(len(snippets())))
def test_readme_python_snippet_runs_as_written(index, tmp_path):
    code = snippets()[index]
    link_dir = tmp_path / "source"
    link_dir.mkdir()
    os.symlink(ROOT, link_dir / "ffmg")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(link_dir), os.environ.get("PYTHONPATH", "")]))
    env.pop("FFMG_TEST_MODE", None)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=env, timeout=600)
    assert out.returncode == 0, f"snippet {index} failed:\n{code}\n--- stderr ---\n{out.stderr[-3000:]}"
