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
    if not any(not a.startswith("-") for a in argv):
        argv.append(os.path.join(HERE, "blender"))
    # Blender has no pytest cache dir to write to in every install; keep runs clean.
    return int(pytest.main(["-p", "no:cacheprovider", "--rootdir", os.path.dirname(HERE), *argv]))


if __name__ == "__main__":
    sys.exit(main())
