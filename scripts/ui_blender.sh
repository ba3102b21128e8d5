#!/usr/bin/env bash
# make test-ui: the extension in a real Blender window, driven by simulated events.
#
#   scripts/ui_blender.sh ZIP [OUT]        (OUT default: out/ui)
#
# Debian trixie's Blender 4.3 (the root scripts/trixie_root.sh builds, as make test-blender-real
# uses) opens a window on an Xvfb display started here on the host (Debian's xvfb package,
# installed with apt-get when missing, as is imagemagick); the X11 socket directory is
# bind-mounted into the root in a private mount namespace. Inside, tests/ui/run_ui.py installs
# the zip and walks the first hour of a user with --enable-event-simulate. It asks for
# screenshots by writing a request file; this script takes them from the host with ImageMagick's
# `import -window root` (Blender's own screenshot is black under Xvfb) and the run's screenshots
# and results.json end up in OUT. Fails on any failed check, a missing result, or a timeout;
# never skips. Needs root.
set -euo pipefail

die() { echo "ui_blender: ERROR: $*" >&2; exit 1; }
log() { echo "ui_blender: $*" >&2; }

[ $# -ge 1 ] || die "usage: $0 ZIP [OUT]"
ZIP=$(readlink -f "$1") || die "no zip given"
[ -f "$ZIP" ] || die "extension zip not found: $ZIP"
[ "$(id -u)" = 0 ] || die "needs root (debootstrap, chroot, mounts)"
REPO=$(cd "$(dirname "$0")/.." && pwd)
OUT=$(mkdir -p "${2:-$REPO/out/ui}" && cd "${2:-$REPO/out/ui}" && pwd)
ROOT=${FFMG_TRIXIE_ROOT:-/var/cache/ffmg/trixie-root}
TIMEOUT=${FFMG_UI_TIMEOUT:-900}
SIZE=${FFMG_UI_SIZE:-1280x960}

need=()
command -v Xvfb >/dev/null 2>&1 || need+=(xvfb)
command -v import >/dev/null 2>&1 || need+=(imagemagick)
command -v xdpyinfo >/dev/null 2>&1 || need+=(x11-utils)
if [ ${#need[@]} -gt 0 ]; then
	log "installing ${need[*]} from Debian"
	apt-get update -qq || die "apt-get update failed"
	DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need[@]}" >/dev/null || die "apt-get install ${need[*]} failed"
fi

# shellcheck source=scripts/trixie_root.sh
. "$REPO/scripts/trixie_root.sh"
ensure_root

for old in "$ROOT"/tmp/ffmg-ui.*; do [ -e "$old" ] && remove_tree "$old"; done
WORK=$(mktemp -d -p "$ROOT/tmp" ffmg-ui.XXXXXX)
IN=/tmp/$(basename "$WORK")
mkdir -p "$WORK/repo" "$WORK/home" "$WORK/tmp" "$WORK/out/ui" "$WORK/out/requests"
tar -C "$REPO" -cf - tests/ui | tar -C "$WORK/repo" -xf -
cp "$ZIP" "$WORK/$(basename "$ZIP")"

# A free display number, and Xvfb on it (ended by its pid on exit).
display=99
while [ -e "/tmp/.X11-unix/X$display" ] || [ -e "/tmp/.X$display-lock" ]; do display=$((display + 1)); done
Xvfb ":$display" -screen 0 "${SIZE}x24" -nolisten tcp +extension GLX >"$WORK/xvfb.log" 2>&1 &
xvfb=$!
blender_pid=
cleanup() {
	[ -n "$blender_pid" ] && kill -TERM -- "-$blender_pid" 2>/dev/null
	kill "$xvfb" 2>/dev/null
	wait 2>/dev/null
	remove_tree "$WORK"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM
for _ in $(seq 50); do DISPLAY=":$display" xdpyinfo >/dev/null 2>&1 && break; sleep 0.2; done
DISPLAY=":$display" xdpyinfo >/dev/null 2>&1 || { cat "$WORK/xvfb.log" >&2; die "Xvfb did not start on :$display"; }
log "Xvfb on :$display ($SIZE); Blender in $ROOT; screenshots to $OUT"

cat >"$WORK/inside.sh" <<'EOF'
set -u
R=$1 IN=$2 ZIP_IN=$3 DISP=$4 W=$5 H=$6
mounted=()
umount_all() {
	local i
	for ((i = ${#mounted[@]} - 1; i >= 0; i--)); do umount -l "${mounted[i]}" 2>/dev/null || true; done
}
trap umount_all EXIT
m() { mount "$@" && mounted+=("${@: -1}"); }
m -t proc proc "$R/proc" || { echo "ui_blender: cannot mount /proc" >&2; exit 1; }
m --rbind /dev "$R/dev" || { echo "ui_blender: cannot bind /dev" >&2; exit 1; }
m --rbind /sys "$R/sys" || echo "ui_blender: warning: /sys not available in the root" >&2
mkdir -p "$R/tmp/.X11-unix"
m --bind /tmp/.X11-unix "$R/tmp/.X11-unix" || { echo "ui_blender: cannot bind the X11 sockets" >&2; exit 1; }
exec chroot "$R" /usr/bin/env -i PATH=/usr/sbin:/usr/bin:/sbin:/bin LANG=C.UTF-8 DISPLAY=":$DISP" \
	HOME="$IN/home" TMPDIR="$IN/tmp" \
	blender --factory-startup --enable-event-simulate --no-window-focus --window-geometry 0 0 "$W" "$H" \
	--python "$IN/repo/tests/ui/${FFMG_UI_SCRIPT:-run_ui.py}" -- "$IN/out" "$ZIP_IN"
EOF

t0=$SECONDS
setsid unshare -m --propagation private -- bash "$WORK/inside.sh" "$ROOT" "$IN" "$IN/$(basename "$ZIP")" \
	"$display" "${SIZE%x*}" "${SIZE#*x}" >"$WORK/blender.log" 2>&1 &
blender_pid=$!
# Serve the screenshot requests until Blender ends (or the timeout).
while kill -0 "$blender_pid" 2>/dev/null; do
	for req in "$WORK"/out/requests/*; do
		[ -e "$req" ] || continue
		name=$(basename "$req")
		DISPLAY=":$display" import -window root "png:$WORK/out/ui/$name.png.tmp" 2>>"$WORK/import.log" &&
			mv "$WORK/out/ui/$name.png.tmp" "$WORK/out/ui/$name.png"
		rm -f "$req"
	done
	if [ $((SECONDS - t0)) -gt "$TIMEOUT" ]; then
		log "timed out after $TIMEOUT s"
		break
	fi
	sleep 0.1
done
set +e
wait "$blender_pid"
status=$?
blender_pid=
set -e
grep '^ui \[' "$WORK/blender.log" >&2 || true
rm -f "$OUT"/*.png "$OUT/results.json" "$OUT/blender.log"
cp "$WORK"/out/ui/*.png "$OUT/" 2>/dev/null || true
cp "$WORK/blender.log" "$OUT/blender.log"
[ -s "$WORK/import.log" ] && { log "import said:"; sort -u "$WORK/import.log" | head -n 5 >&2; }
[ -f "$WORK/out/results.json" ] || { tail -n 40 "$WORK/blender.log" >&2; die "Blender wrote no results (status $status; log in $OUT/blender.log)"; }
cp "$WORK/out/results.json" "$OUT/results.json"
failed=$(grep -c '"ok": false' "$OUT/results.json" || true)
passed=$(grep -c '"ok": true' "$OUT/results.json" || true)
log "$passed passed, $failed failed in $((SECONDS - t0)) s; screenshots and results.json in $OUT"
echo "$passed passed, $failed failed"
[ "$failed" = 0 ] && [ "$passed" -gt 0 ]
