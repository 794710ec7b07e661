#!/usr/bin/env bash
# The bpy-module version matrix: one virtual environment per Blender version, in a cache folder
# OUTSIDE the repository, each running the bpy test files named in tests/bpy_matrix_files.txt.
#
#   bash scripts/bpy_matrix.sh setup 4.2.23     # idempotent; last line: a python to run tests
#   bash scripts/bpy_matrix.sh test 4.5.17 [-x -q ...]   # set up, then pytest -m bpy on that list
#   bash scripts/bpy_matrix.sh                  # test every version below, one after another
#
# Versions and why: 4.2.23 (4.2 LTS, the manifest's minimum: actions before slots), 4.5.17
# (4.5 LTS: slotted actions with the legacy action.fcurves still there), 5.0.1 (the .venv's
# version: channelbag-only actions), 5.3.1 (the current Blender, Python 3.13 only).
# Python 3.11 versions: `python3.11 -m venv $CACHE/bpy/<version>` on this machine, pinned by
# requirements.lock (its bpy line replaced). Python 3.13 versions (5.1+): this Debian 12 has no
# 3.13, so the venv lives in the Debian 13 root of scripts/real_blender.sh (/opt/signgen-bpy/
# <version> inside it), its wheels are downloaded outside for Python 3.13 (`pip download
# --only-binary=:all: --platform manylinux_2_28_x86_64 --python-version 3.13`) and installed
# inside with `--no-index`; $CACHE/bin/bpy-<version>-python runs it through trixie-run (the
# repository and ../shared at the same paths).
# Needs: network to PyPI the first time, about 1.2 GB of disk per version, 1-3 minutes per
# version to set up (download + install; measured figures in docs/blender_versions.md); root
# and scripts/real_blender.sh for the 3.13 versions. Environment: SIGNGEN_CACHE (default
# /var/cache/signgen), PYTHON311 (default python3.11).
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cache="${SIGNGEN_CACHE:-/var/cache/signgen}"
VERSIONS=(4.2.23 4.5.17 5.0.1 5.3.1)
# Python 3.13 pins (requirements.lock is for 3.11: scipy 1.13 has no cp313 wheel).
pip_python="$repo/.venv/bin/python"  # any Python with pip, for the downloads
[ -x "$pip_python" ] || pip_python=python3
PINS313="onnxruntime==1.32.0 pose-format==0.15.0 scipy==1.17.1 pytest==9.2.0"

log() { echo "bpy_matrix: $*" >&2; }
fail() { log "ERROR: $*"; exit 1; }

python_for() {  # the Python minor version a bpy release is built for
  case "$1" in
    4.*|5.0.*) echo 3.11 ;;
    *) echo 3.13 ;;
  esac
}

setup_311() {
  local version="$1" venv="$cache/bpy/$1" py="${PYTHON311:-python3.11}"
  local want; want="$(cat "$repo/requirements.lock" | sha256sum | cut -d' ' -f1) $version"
  if [ "$(cat "$venv/.signgen-stamp" 2>/dev/null)" != "$want" ]; then
    command -v "$py" >/dev/null || fail "bpy $version needs Python 3.11 ($py not found)"
    rm -rf "$venv"
    "$py" -m venv "$venv" || fail "cannot create a Python 3.11 venv in $venv"
    # The lock without its bpy, torch and training-only pins: the bpy tests need none of them.
    grep -v -E '^(bpy|torch|nvidia-|triton|transformers|tokenizers|safetensors|huggingface)' \
      "$repo/requirements.lock" > "$venv/constraints.txt"
    log "pip install bpy==$version (+ numpy, scipy, onnxruntime, pose-format, pytest) into $venv"
    "$venv/bin/python" -m pip install --quiet "bpy==$version" numpy scipy onnxruntime \
      pose-format pytest -c "$venv/constraints.txt" >&2 \
      || fail "pip install of bpy==$version for Python 3.11 failed"
    echo "$want" > "$venv/.signgen-stamp"
  fi
  echo "$venv/bin/python"
}

setup_313() {
  local version="$1"
  local trixie; trixie="$(bash "$repo/scripts/real_blender.sh" | tail -1)" \
    || fail "bpy $version needs the Debian 13 root of scripts/real_blender.sh (Python 3.13)"
  local run; run="$(dirname "$trixie")/trixie-run"
  local inside="/opt/signgen-bpy/$version" rootfs="$cache/trixie"
  local wheels="$cache/wheels/bpy-$version" wrapper="$cache/bin/bpy-$version-python"
  local want="bpy==$version $PINS313"
  if [ "$(cat "$rootfs$inside/.signgen-stamp" 2>/dev/null)" != "$want" ]; then
    log "pip download (cp313, manylinux_2_28_x86_64): $want"
    # shellcheck disable=SC2086
    "$pip_python" -m pip download --quiet --only-binary=:all: --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 \
      --python-version 3.13 -d "$wheels" $want >&2 \
      || fail "pip download of bpy==$version and its dependencies for Python 3.13 failed"
    rm -rf "$rootfs$inside"
    "$run" python3.13 -m venv "$inside" || fail "cannot create a Python 3.13 venv in the root"
    # shellcheck disable=SC2086
    SIGNGEN_BIND="$wheels" "$run" "$inside/bin/python" -m pip install --quiet --no-index \
      --find-links "$wheels" $want >&2 || fail "pip install of $want inside the root failed"
    echo "$want" > "$rootfs$inside/.signgen-stamp"
  fi
  printf '#!/usr/bin/env bash\n# bpy %s (Python 3.13) in the Debian 13 root\nexec "%s" "%s/bin/python" "$@"\n' \
    "$version" "$run" "$inside" > "$wrapper"
  chmod +x "$wrapper"
  echo "$wrapper"
}

setup() {
  case "$(python_for "$1")" in
    3.11) setup_311 "$1" ;;
    3.13) setup_313 "$1" ;;
  esac
}

run_tests() {
  local version="$1"; shift
  local py; py="$(setup "$version" | tail -1)"
  local got
  got="$(cd "$repo" && "$py" -c 'import bpy; print(bpy.app.version_string)' 2>/dev/null | tail -1)" \
    || fail "bpy $version was installed but does not import"
  log "bpy $version (reports '$got'): pytest -m bpy"
  cd "$repo"
  # SIGNGEN_BPY_ONLY: collect only test files that use bpy (the others may need torch).
  # Unless test files or folders were named: the matrix's named list (tests/bpy_matrix_files.txt).
  local paths=()
  local named=0
  for a in "$@"; do case "$a" in tests*) named=1 ;; esac; done
  if [ "$named" = 0 ]; then
    while read -r f; do paths+=("tests/$f"); done < <(grep -v '^\s*\(#\|$\)' tests/bpy_matrix_files.txt)
  fi
  SIGNGEN_BPY_ONLY=1 SIGNGEN_EXPECT_BPY="$version" exec "$py" -m pytest -m bpy \
    -p no:cacheprovider "$@" "${paths[@]}"
}

case "${1:-all}" in
  setup) [ $# -ge 2 ] || fail "usage: $0 setup VERSION"; setup "$2" ;;
  test) [ $# -ge 2 ] || fail "usage: $0 test VERSION [pytest args]"; v="$2"; shift 2
        run_tests "$v" "$@" ;;
  all) status=0
       for v in "${VERSIONS[@]}"; do
         start=$SECONDS
         if (run_tests "$v" -q); then r=passed; else r=FAILED; status=1; fi
         log "bpy $v: $r in $((SECONDS - start)) s"
       done
       exit $status ;;
  *) fail "usage: $0 [setup VERSION | test VERSION [pytest args] | all]" ;;
esac
