"""Make the extension importable as ``ffmg`` from a virtual environment (``make venv`` runs it).

    python scripts/venv_link.py        (with the environment's python)

Puts a symlink ``ffmg`` → this source tree in ``<env>/ffmg-source`` and that folder on the
environment's path (a .pth file), so a script run with the environment's python can write
``import bpy, ffmg; ffmg.register()``.
"""

from __future__ import annotations

import os
import site
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main() -> int:
    if sys.prefix == sys.base_prefix:
        print("venv_link: not inside a virtual environment; nothing done", file=sys.stderr)
        return 1
    link_dir = os.path.join(sys.prefix, "ffmg-source")
    os.makedirs(link_dir, exist_ok=True)
    link = os.path.join(link_dir, "ffmg")
    if os.path.lexists(link):
        os.remove(link)
    os.symlink(ROOT, link)
    with open(os.path.join(site.getsitepackages()[0], "ffmg-source.pth"), "w") as fh:
        fh.write(link_dir + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
