# Shared by real_blender.sh and ui_blender.sh (sourced, not run): Debian trixie's Blender 4.3 in a
# debootstrap root, built once and reused (FFMG_TRIXIE_ROOT, default /var/cache/ffmg/trixie-root);
# rebuilt when missing, incomplete or broken. It is built WITHOUT python3-scipy, so the extension
# can only get scipy from its bundled cp313 wheel. The mirror is the URIs: line of
# /etc/apt/sources.list.d/debian.sources (or FFMG_DEBIAN_MIRROR). Callers define die and log,
# set ROOT, and call ensure_root (which takes the root's lock on fd 9 and keeps it).
SUITE=trixie
PACKAGES=blender,python3-numpy,python3-pytest,libegl1,libgl1-mesa-dri
# Anything that changes the root's contents changes this line, which forces a rebuild.
STAMP_LINE="$SUITE minbase $PACKAGES v1"
STAMP=$ROOT/.ffmg-root

mirror() {
	local uri=${FFMG_DEBIAN_MIRROR:-}
	if [ -z "$uri" ] && [ -f /etc/apt/sources.list.d/debian.sources ]; then
		uri=$(awk '$1 == "URIs:" { print $2; exit }' /etc/apt/sources.list.d/debian.sources)
	fi
	if [ -z "$uri" ] && [ -f /etc/apt/sources.list ]; then
		uri=$(awk '$1 == "deb" && $2 !~ /^\[/ && $2 !~ /security/ { print $2; exit }' /etc/apt/sources.list)
	fi
	[ -n "$uri" ] || die "no Debian mirror found in /etc/apt/sources.list.d/debian.sources (URIs: line)"
	echo "$uri"
}

root_ok() {
	[ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$STAMP_LINE" ] || return 1
	[ -x "$ROOT/usr/bin/blender" ] || return 1
	chroot "$ROOT" /usr/bin/python3 -c 'import numpy, pytest' >/dev/null 2>&1 || return 1
	# No scipy outside the extension: the suite can only get it from the bundled wheel.
	! chroot "$ROOT" /usr/bin/python3 -c 'import scipy' >/dev/null 2>&1 || return 1
}

# Remove a directory tree, refusing if anything is mounted beneath it (never follow a bind
# mount of /dev or the repository into rm -rf).
remove_tree() {
	local dir=$1
	[ -e "$dir" ] || return 0
	if findmnt -rn -o TARGET | awk -v d="$dir" 'index($0, d "/") == 1 || $0 == d' | grep -q .; then
		die "refusing to remove $dir: something is mounted under it (see findmnt)"
	fi
	rm -rf --one-file-system "$dir"
}

build_root() {
	if ! command -v debootstrap >/dev/null 2>&1; then
		log "installing debootstrap"
		apt-get update -qq || die "apt-get update failed"
		DEBIAN_FRONTEND=noninteractive apt-get install -y -qq debootstrap >/dev/null ||
			die "apt-get install debootstrap failed"
	fi
	local uri tmp
	uri=$(mirror)
	tmp=$ROOT.build
	remove_tree "$tmp"
	remove_tree "$ROOT"
	log "building the $SUITE root in $ROOT from $uri (a few minutes; log in $tmp.log)"
	local t0=$SECONDS
	# debootstrap mounts /proc and /sys inside the target; a private namespace guarantees
	# that they go away with it even if debootstrap fails half way.
	if ! unshare -m --propagation private -- \
		debootstrap --variant=minbase --include="$PACKAGES" "$SUITE" "$tmp" "$uri" >"$tmp.log" 2>&1; then
		tail -n 30 "$tmp.log" >&2
		die "debootstrap failed (full log: $tmp.log)"
	fi
	if chroot "$tmp" dpkg-query -W -f='${Status}' python3-scipy 2>/dev/null | grep -q 'ok installed'; then
		die "python3-scipy got into the root; the run could not prove the bundled wheel"
	fi
	chroot "$tmp" apt-get clean >/dev/null 2>&1 || true
	# Blender reads the mount table for its file browser; minbase has no /etc/mtab.
	[ -e "$tmp/etc/mtab" ] || ln -s ../proc/self/mounts "$tmp/etc/mtab"
	echo "$STAMP_LINE" >"$tmp/.ffmg-root"
	mv "$tmp" "$ROOT"
	rm -f "$tmp.log"
	log "root built in $((SECONDS - t0)) s"
}

ensure_root() {
	mkdir -p "$(dirname "$ROOT")"
	exec 9>"$(dirname "$ROOT")/.$(basename "$ROOT").lock"
	flock 9
	if root_ok; then
		log "reusing the $SUITE root in $ROOT"
	else
		[ -e "$ROOT" ] && log "the root in $ROOT is missing pieces or broken: rebuilding"
		build_root
		root_ok || die "the freshly built root in $ROOT does not work"
	fi
}

