#!/usr/bin/env bash
# Idempotent set-up: a project-local virtual environment in .venv/ with the pinned requirements.
#   bash scripts/setup.sh        everything (tests, training, evaluation): requirements.txt
#   bash scripts/setup.sh run    only the main job (demo, batch, add-on): requirements-run.txt
#                                (Blender as a module + onnxruntime; no torch, ~1 min)
# Re-running it is cheap: it reinstalls only when the requirement files or the lock changed;
# a full set-up also satisfies `run`.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
mode="${1:-full}"
case "$mode" in
  full) reqs=requirements.txt ;;
  run) reqs=requirements-run.txt ;;
  *) echo "setup.sh: unknown mode '$mode' (use 'run' or nothing)" >&2; exit 2 ;;
esac
python="${PYTHON:-python3.11}"
command -v "$python" >/dev/null 2>&1 || python=python3
if [ ! -x .venv/bin/python ]; then
  "$python" -m venv .venv
fi
hash_of() { cat "$@" requirements.lock | sha256sum | cut -d' ' -f1; }
full_want="$(hash_of requirements.txt requirements-run.txt)"
run_want="$(hash_of requirements-run.txt)"
full_stamp=.venv/.signgen-requirements.sha256
run_stamp=.venv/.signgen-requirements-run.sha256
if [ -f "$full_stamp" ] && [ "$(cat "$full_stamp")" = "$full_want" ]; then
  :  # everything is installed
elif [ "$mode" = run ] && [ -f "$run_stamp" ] && [ "$(cat "$run_stamp")" = "$run_want" ]; then
  :  # the main job's packages are installed
else
  .venv/bin/python -m pip install --quiet --upgrade pip
  .venv/bin/python -m pip install --quiet -r "$reqs" -c requirements.lock
  if [ "$mode" = full ]; then
    echo "$full_want" > "$full_stamp"
  fi
  echo "$run_want" > "$run_stamp"
fi
echo "SignGen environment ready ($mode): $root/.venv"
