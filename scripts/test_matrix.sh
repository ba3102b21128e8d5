#!/usr/bin/env bash
# The supported-version matrix on the bpy module: the Blender tests on bpy 4.2 LTS and
# 5.0 (Python 3.11, numpy 1.26 as those Blenders ship), and the core tests on numpy 2.
# (.venv covers 4.5 LTS; `make test-blender-real` covers Blender 4.3 with Python 3.13.)
# Each environment is cached in ~/.cache/ffmg-venvs and reused.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3.11}
CACHE=${FFMG_VENV_CACHE:-$HOME/.cache/ffmg-venvs}
mkdir -p "$CACHE"

venv() {  # venv NAME REQUIREMENT... → path of a ready environment
    local dir="$CACHE/$1"; shift
    local want="$*"
    if [[ ! -x "$dir/bin/python" || "$(cat "$dir/.installed" 2>/dev/null)" != "$want" ]]; then
        rm -rf "$dir"
        "$PYTHON" -m venv "$dir" >&2
        "$dir/bin/python" -m pip install --quiet "$@" >&2
        echo "$want" > "$dir/.installed"
    fi
    echo "$dir"
}

status=0
for version in 4.2.23 5.0.1; do
    env=$(venv "bpy-$version" "bpy==$version" "numpy>=1.26,<2" "scipy==1.15.3" "pytest==9.2.0")
    echo "== Blender tests on bpy $version"
    "$env/bin/python" -m pytest -q tests/blender || status=1
done
env=$(venv core-numpy2 "numpy>=2,<3" "scipy==1.15.3" "pytest==9.2.0" "hypothesis==6.173.2")
echo "== core tests on numpy $("$env/bin/python" -c 'import numpy; print(numpy.__version__)')"
"$env/bin/python" -m pytest -q tests/core || status=1
exit $status
