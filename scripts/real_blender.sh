#!/usr/bin/env bash
# A real Blender (Debian 13 "trixie"'s Blender 4.3.2, Python 3.13) on this Debian 12 machine,
# set up idempotently in a cache folder OUTSIDE the repository:
#
#   bash scripts/real_blender.sh          # last line printed: the path of a `blender` wrapper
#   "$(bash scripts/real_blender.sh | tail -1)" -b --factory-startup --python-expr '...'
#
# What it does (each step skipped when its stamp says it is done):
#   1. `debootstrap --variant=minbase trixie $CACHE/trixie` (Debian's mirror);
#   2. inside that root: `apt-get install --no-install-recommends blender libegl1 libegl-mesa0
#      libgl1-mesa-dri python3-numpy python3-pip python3-venv xvfb xauth imagemagick xdotool`
#      (without libEGL Blender aborts while rendering; Debian's Blender does not pull numpy,
#      which Blender's own builds bundle);
#   3. onnxruntime and pose-format for Blender's own Python 3.13: cp313 wheels are downloaded
#      OUTSIDE the root with `pip download --only-binary=:all: --platform manylinux_2_28_x86_64
#      --python-version 3.13` into $CACHE/wheels/py313, then installed INSIDE with
#      `pip install --no-index --find-links` (so the root itself needs no network for PyPI);
#   4. writes $CACHE/bin/trixie-run (runs a command in the root) and $CACHE/bin/blender.
# The wrappers enter a private mount namespace (`unshare --mount`, so no mount leaks), bind /dev,
# /proc, /sys, /tmp, the caller's working directory, the repository that holds it (found by
# walking up to blender_manifest.toml), that repository's ../shared and every path in
# $SIGNGEN_BIND (colon-separated) at the SAME paths inside the root, then chroot and exec.
# With SIGNGEN_HIDE_SITE_PACKAGES=1 the root's /usr/local/lib/python3.13/dist-packages (the
# onnxruntime/pose-format of step 3) is hidden, so an extension must bring its own wheels.
#
# Needs: root (debootstrap, chroot, mount namespaces), network to deb.debian.org and PyPI on the
# first run, about 2.5 GB of disk in $CACHE, and 4-8 minutes the first time (measured: 22 s
# debootstrap, the rest apt-get and wheel downloads); later runs take under a second.
# Environment: SIGNGEN_CACHE (default /var/cache/signgen), SIGNGEN_DEBIAN_MIRROR, PYTHON (a
# Python with pip, for the downloads; default the repository's .venv, else python3).
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cache="${SIGNGEN_CACHE:-/var/cache/signgen}"
rootfs="$cache/trixie"
mirror="${SIGNGEN_DEBIAN_MIRROR:-http://deb.debian.org/debian}"
python="${PYTHON:-$repo/.venv/bin/python}"
[ -x "$python" ] || python=python3
packages="blender libegl1 libegl-mesa0 libgl1-mesa-dri python3-numpy python3-pip python3-venv xvfb xauth imagemagick xdotool"
# Versions the add-on needs in Blender's Python (the same pins as requirements.txt).
wheels313="onnxruntime==1.32.0 pose-format==0.15.0"

log() { echo "real_blender: $*" >&2; }
fail() { log "ERROR: $*"; exit 1; }
[ "$(id -u)" = 0 ] || fail "needs root (debootstrap, chroot and mount namespaces)"
mkdir -p "$cache/bin" "$cache/wheels"
exec 9>"$cache/.real_blender.lock"
flock 9  # two callers at once: the second waits, then finds everything done

# ---- 1. the Debian 13 root
if [ ! -f "$rootfs/.signgen-base" ]; then
  command -v debootstrap >/dev/null || { apt-get update -qq && apt-get install -y -qq debootstrap; } >&2
  rm -rf "$rootfs.partial" "$rootfs"
  log "debootstrap trixie into $rootfs (a few minutes)"
  debootstrap --variant=minbase trixie "$rootfs.partial" "$mirror" >&2 \
    || fail "debootstrap trixie failed (mirror $mirror reachable?)"
  mv "$rootfs.partial" "$rootfs"
  touch "$rootfs/.signgen-base"
fi

# ---- 4 (first, the later steps use it). The wrappers.
cat > "$cache/bin/trixie-run" <<EOF
#!/usr/bin/env bash
# Runs a command inside the Debian 13 root $rootfs (made by scripts/real_blender.sh) with /tmp,
# the working directory, its repository, the repository's ../shared and \$SIGNGEN_BIND bound at
# the same paths. Private mount namespace: the binds vanish with the command.
set -euo pipefail
rootfs="$rootfs"
if [ -z "\${SIGNGEN_TRIXIE_NS:-}" ]; then
  SIGNGEN_TRIXIE_NS=1 exec unshare --mount --propagation private -- "\$0" "\$@"
fi
unset SIGNGEN_TRIXIE_NS
bind() {  # bind \$1 at the same path inside the root (directories only)
  [ -d "\$1" ] || return 0
  local p; p="\$(realpath "\$1")"
  mkdir -p "\$rootfs\$p" && mount --rbind "\$p" "\$rootfs\$p"
}
mount --rbind /dev "\$rootfs/dev"
mount -t proc proc "\$rootfs/proc"
mount --rbind /sys "\$rootfs/sys"
bind /tmp
here="\$PWD"; top="\$here"
while [ "\$top" != / ] && [ ! -f "\$top/blender_manifest.toml" ]; do top="\$(dirname "\$top")"; done
if [ "\$top" != / ]; then bind "\$top"; bind "\$top/../shared"; fi
bind "\$here"
IFS=: read -r -a extra <<< "\${SIGNGEN_BIND:-}"
for p in "\${extra[@]}"; do [ -n "\$p" ] && bind "\$p"; done
if [ -n "\${SIGNGEN_HIDE_SITE_PACKAGES:-}" ]; then
  mount -t tmpfs tmpfs "\$rootfs/usr/local/lib/python3.13/dist-packages"
fi
exec chroot "\$rootfs" /usr/bin/env PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \\
  /bin/sh -c 'cd "\$1" 2>/dev/null || cd /; shift; exec "\$@"' sh "\$here" "\$@"
EOF
cat > "$cache/bin/blender" <<EOF
#!/usr/bin/env bash
# Debian 13's Blender in $rootfs, arguments passed through (see trixie-run).
exec "$cache/bin/trixie-run" /usr/bin/blender "\$@"
EOF
chmod +x "$cache/bin/trixie-run" "$cache/bin/blender"
run_in_root() { "$cache/bin/trixie-run" "$@"; }

# ---- 2. Blender and its libraries from Debian 13
if [ "$(cat "$rootfs/.signgen-apt" 2>/dev/null)" != "$packages" ]; then
  log "apt-get install in the root: $packages"
  cp /etc/resolv.conf "$rootfs/etc/resolv.conf"
  [ -e "$rootfs/etc/mtab" ] || ln -s ../proc/self/mounts "$rootfs/etc/mtab"  # Blender reads it
  run_in_root env DEBIAN_FRONTEND=noninteractive apt-get update -qq > "$cache/apt.log" 2>&1 \
    || fail "apt-get update inside the root failed: $(tail -5 "$cache/apt.log")"
  # shellcheck disable=SC2086
  run_in_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
    $packages >> "$cache/apt.log" 2>&1 \
    || fail "apt-get install $packages inside the root failed: $(tail -5 "$cache/apt.log")"
  run_in_root apt-get clean
  echo "$packages" > "$rootfs/.signgen-apt"
fi

# ---- 3. onnxruntime + pose-format for Blender's Python 3.13 (wheels from outside)
if [ "$(cat "$rootfs/.signgen-wheels" 2>/dev/null)" != "$packages|$wheels313" ]; then
  log "pip download (cp313, manylinux_2_28_x86_64): $wheels313"
  # shellcheck disable=SC2086
  "$python" -m pip download --quiet --only-binary=:all: --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 \
    --python-version 3.13 -d "$cache/wheels/py313" $wheels313 >&2 \
    || fail "pip download of $wheels313 for Python 3.13 failed"
  # Debian's python3-numpy (Blender's own) satisfies numpy, so pip keeps it. The root's
  # /usr/local site-packages holds only what this step installs: start it afresh.
  rm -rf "$rootfs/usr/local/lib/python3.13/dist-packages"
  mkdir -p "$rootfs/usr/local/lib/python3.13/dist-packages"
  # shellcheck disable=SC2086
  SIGNGEN_BIND="$cache/wheels/py313" run_in_root python3.13 -m pip install --quiet \
    --break-system-packages --no-index --find-links "$cache/wheels/py313" $wheels313 >&2 \
    || fail "pip install of $wheels313 inside the root failed"
  echo "$packages|$wheels313" > "$rootfs/.signgen-wheels"
fi

# ---- check: the binary starts and imports what the add-on needs
check="$("$cache/bin/blender" -b --factory-startup --python-exit-code 1 --python-expr \
  'import sys, bpy, onnxruntime, pose_format; print("SIGNGEN_OK", bpy.app.version_string, sys.version.split()[0])' \
  2>&1)" || fail "the Blender in $rootfs does not start: ${check: -2000}"
grep -q SIGNGEN_OK <<< "$check" || fail "the Blender in $rootfs printed no check line: ${check: -2000}"
log "$(grep SIGNGEN_OK <<< "$check")"
echo "$cache/bin/blender"
