#!/usr/bin/env bash
# Run the Blender test suite inside a real Blender binary: Debian trixie's Blender 4.3
# (system Python 3.13, numpy 2), with the built extension zip installed by Blender itself.
#
#   scripts/real_blender.sh ZIP [pytest args]        (make test-blender-real)
#
# The trixie root is built once with debootstrap and reused (FFMG_TRIXIE_ROOT, default
# /var/cache/ffmg/trixie-root); it is rebuilt when missing, incomplete or broken. It is built
# WITHOUT python3-scipy, so the extension can only get scipy from its bundled cp313 wheel;
# the run checks and prints where scipy came from. The mirror is the URIs: line of
# /etc/apt/sources.list.d/debian.sources (or FFMG_DEBIAN_MIRROR).
#
# Every mount (/proc, /dev, /sys for Blender; debootstrap's own) lives in a private mount
# namespace (unshare -m) that ends with the run, so nothing is left mounted on the host, even
# after a failure or a kill; a trap also unmounts explicitly. Needs root. There is no skip:
# if the root cannot be built or Blender cannot run, this fails.
set -euo pipefail

die() { echo "real_blender: ERROR: $*" >&2; exit 1; }
log() { echo "real_blender: $*" >&2; }

[ $# -ge 1 ] || die "usage: $0 ZIP [pytest args]"
ZIP=$(readlink -f "$1") || die "no zip given"
shift
[ -f "$ZIP" ] || die "extension zip not found: $ZIP"
[ "$(id -u)" = 0 ] || die "needs root (debootstrap, chroot, mounts)"

REPO=$(cd "$(dirname "$0")/.." && pwd)
ROOT=${FFMG_TRIXIE_ROOT:-/var/cache/ffmg/trixie-root}
TIMEOUT=${FFMG_REAL_TIMEOUT:-3000}
# shellcheck source=scripts/trixie_root.sh
. "$REPO/scripts/trixie_root.sh"
ensure_root

# Stage what the tests need inside the root: the tests, the project's pytest config, the
# source (as make test-installed has it) and the zip. Nothing is written into the repository.
# Runs are serialised by the lock above, so any earlier run directory is a leftover.
for old in "$ROOT"/tmp/ffmg-run.*; do [ -e "$old" ] && remove_tree "$old"; done
WORK=$(mktemp -d -p "$ROOT/tmp" ffmg-run.XXXXXX)
cleanup() { remove_tree "$WORK"; }
trap cleanup EXIT
IN=/tmp/$(basename "$WORK")
mkdir -p "$WORK/repo" "$WORK/home" "$WORK/tmp"
tar -C "$REPO" --exclude=__pycache__ --exclude='*.pyc' -cf - \
	pyproject.toml README.md __init__.py blender_manifest.toml settings.py blender_io.py ffmg_addon operators panels tests |
	tar -C "$WORK/repo" -xf -
cp "$ZIP" "$WORK/$(basename "$ZIP")"
ZIP_IN=$IN/$(basename "$ZIP")

# Inside the namespace: mount, run Blender twice in the chroot (the suite, then a report of
# the versions and of where scipy comes from), unmount. Exit status is the suite's.
cat >"$WORK/inside.sh" <<'EOF'
set -u
R=$1 IN=$2 ZIP_IN=$3 TIMEOUT=$4
shift 4
mounted=()
umount_all() {
	local i
	for ((i = ${#mounted[@]} - 1; i >= 0; i--)); do umount -l "${mounted[i]}" 2>/dev/null || true; done
}
trap umount_all EXIT
m() { mount "$@" && mounted+=("${@: -1}"); }
m -t proc proc "$R/proc" || { echo "real_blender: cannot mount /proc" >&2; exit 1; }
m --rbind /dev "$R/dev" || { echo "real_blender: cannot bind /dev" >&2; exit 1; }
m --rbind /sys "$R/sys" || echo "real_blender: warning: /sys not available in the root" >&2
run() {
	chroot "$R" /usr/bin/env -i PATH=/usr/sbin:/usr/bin:/sbin:/bin LANG=C.UTF-8 \
		HOME="$IN/home" TMPDIR="$IN/tmp" FFMG_TEST_MODE=installed FFMG_ZIP="$ZIP_IN" \
		/bin/sh -c 'cd "$0" && exec "$@"' "$IN/repo" "$@"
}
run timeout --foreground --kill-after=30 "$TIMEOUT" blender -b --python-exit-code 1 --python tests/run.py -- "$@"
status=$?
echo "real_blender: ---- versions: a second Blender session installs the same zip ----"
run timeout --foreground --kill-after=30 300 blender -b --python-exit-code 1 --python-expr '
import os, sys, bpy, numpy
print("real_blender: Blender", bpy.app.version_string, "| Python", sys.version.split()[0], "| numpy", numpy.__version__)
zip_path = os.environ["FFMG_ZIP"]
bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
import scipy
ext = os.path.join(bpy.utils.user_resource("EXTENSIONS"), ".local")
bundled = os.path.abspath(scipy.__file__).startswith(os.path.abspath(ext) + os.sep)
print("real_blender: scipy", scipy.__version__, "from", os.path.dirname(scipy.__file__),
      "(the bundled wheel)" if bundled else "(NOT the bundled wheel)")
sys.exit(0 if bundled else 1)
' 2>&1 | grep '^real_blender:'
[ "${PIPESTATUS[0]}" = 0 ] || { echo "real_blender: ERROR: scipy did not come from the bundled wheel" >&2; [ "$status" = 0 ] && status=1; }
exit "$status"
EOF

log "running the suite: Blender in $ROOT, zip $(basename "$ZIP"), HOME $IN/home, pytest args: ${*:-(none)}"
t0=$SECONDS
# In its own process group, so that an interrupt stops Blender too (and with it the namespace
# and its mounts) before the run directory is removed.
setsid unshare -m --propagation private -- bash "$WORK/inside.sh" "$ROOT" "$IN" "$ZIP_IN" "$TIMEOUT" "$@" &
child=$!
stop() {
	kill -TERM -- "-$child" 2>/dev/null
	wait "$child" 2>/dev/null
	exit "$1"
}
trap 'stop 130' INT
trap 'stop 143' TERM
set +e
wait "$child"
status=$?
set -e
log "suite finished with status $status in $((SECONDS - t0)) s"
exit "$status"
