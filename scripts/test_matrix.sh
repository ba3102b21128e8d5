#!/usr/bin/env bash
# The supported-version matrix on the bpy module: the Blender tests on bpy 4.2 LTS and 5.0
# (Python 3.11, numpy 1.26 as those Blenders ship) from the source tree, on bpy 5.3 (Python
# 3.13, numpy 2) against the installed linux zip with only its bundled scipy (no scipy in that
# environment), and the core tests on numpy 2. (.venv covers 4.5 LTS; `make test-blender-real`
# covers Debian's Blender 4.3 with Python 3.13.) Each environment is cached in
# ~/.cache/ffmg-venvs and reused.
#
#   scripts/test_matrix.sh [ZIP]     (make test-matrix passes dist's linux zip)
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3.11}
PYTHON313=${PYTHON313:-python3.13}
CACHE=${FFMG_VENV_CACHE:-$HOME/.cache/ffmg-venvs}
ZIP=${1:-$(ls dist/ffmg-*-linux_x64.zip 2>/dev/null | head -n 1)}
mkdir -p "$CACHE"

venv() {  # venv PYTHON NAME REQUIREMENT... → path of a ready environment
    local python=$1 dir="$CACHE/$2"; shift 2
    local want="$*"
    if [[ ! -x "$dir/bin/python" || "$(cat "$dir/.installed" 2>/dev/null)" != "$want" ]]; then
        rm -rf "$dir"
        PYENV_VERSION=${PYENV_VERSION:-} "$python" -m venv "$dir" >&2
        "$dir/bin/python" -m pip install --quiet "$@" >&2
        echo "$want" > "$dir/.installed"
    fi
    echo "$dir"
}

status=0
for version in 4.2.23 5.0.1; do
    env=$(venv "$PYTHON" "bpy-$version" "bpy==$version" "numpy>=1.26,<2" "scipy==1.15.3" "pytest==9.2.0")
    echo "== Blender tests on bpy $version"
    "$env/bin/python" -m pytest -q tests/blender || status=1
done
# bpy 5.1+ wheels need Python 3.13 (pyenv's 3.13.0 here).
env=$(PYENV_VERSION=3.13.0 venv "$PYTHON313" bpy-5.3.1 "bpy==5.3.1" "pytest==9.2.0")
if "$env/bin/python" -c 'import scipy' >/dev/null 2>&1; then
    echo "test_matrix: scipy is installed in $env: the bundled wheel would not be proven" >&2
    status=1
fi
[ -f "$ZIP" ] || { echo "test_matrix: no linux zip to install (make dist-linux)" >&2; exit 1; }
echo "== Blender tests on bpy 5.3.1 (Python 3.13, numpy $("$env/bin/python" -c 'import numpy; print(numpy.__version__)')), the installed zip"
home=$(mktemp -d)
HOME=$home BLENDER_USER_RESOURCES=$home/blender FFMG_TEST_MODE=installed FFMG_ZIP=$(readlink -f "$ZIP") \
    "$env/bin/python" -m pytest -q tests/blender || status=1
rm -rf "$home"
env=$(venv "$PYTHON" core-numpy2 "numpy>=2,<3" "scipy==1.15.3" "pytest==9.2.0" "hypothesis==6.173.2")
echo "== core tests on numpy $("$env/bin/python" -c 'import numpy; print(numpy.__version__)')"
"$env/bin/python" -m pytest -q tests/core || status=1
exit $status
