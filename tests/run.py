"""Run the Blender tests inside Blender:

    blender -b --python-exit-code 1 --python tests/run.py -- [pytest args]

Without arguments it runs tests/blender. Exits with pytest's status, so a failing test
fails the Blender process.
"""

import os
import sys

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))


def main() -> int:
    argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else []
    # Only a test path replaces the default (not an option's value, as in -k NAME).
    if not any(not a.startswith("-") and os.path.exists(a.split("::")[0]) for a in argv):
        argv.append(os.path.join(HERE, "blender"))
    # tests/pytest.ini makes tests/ the rootdir (the repository root is the extension package).
    return int(pytest.main(["-c", os.path.join(HERE, "pytest.ini"), "--rootdir", HERE, *argv]))


if __name__ == "__main__":
    sys.exit(main())
