#!/usr/bin/env bash
# Idempotent set-up: a project-local virtual environment in .venv/ with the pinned requirements.
# Re-running it is cheap: it reinstalls only when requirements.txt or requirements.lock changed.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
python="${PYTHON:-python3.11}"
command -v "$python" >/dev/null 2>&1 || python=python3
if [ ! -x .venv/bin/python ]; then
  "$python" -m venv .venv
fi
stamp=.venv/.signgen-requirements.sha256
want="$(cat requirements.txt requirements.lock | sha256sum | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  .venv/bin/python -m pip install --quiet --upgrade pip
  .venv/bin/python -m pip install --quiet -r requirements.txt -c requirements.lock
  echo "$want" > "$stamp"
fi
echo "SignGen environment ready: $root/.venv"
