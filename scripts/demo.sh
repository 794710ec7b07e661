#!/usr/bin/env bash
# The main job on a fresh machine: set up .venv (idempotent), then text in -> generated skeleton
# -> baked onto SignGen's default character -> out/demo/ (.blend, rendered preview frames,
# BVH, KALS violations, summary.json). Extra arguments go to scripts/signgen_batch.py.
#   bash scripts/demo.sh                                   # the default sentence
#   bash scripts/demo.sh --text "kleine kinder essen pizza" --sign-language sgg
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/setup.sh" run   # the main job only: no torch
cd "$root"
args=("$@")
if [ ${#args[@]} -eq 0 ] || [[ ! " ${args[*]} " =~ " --text " && ! " ${args[*]} " =~ " --input " && ! " ${args[*]} " =~ " --keypoints " ]]; then
  args+=(--text "und nun die wettervorhersage für morgen. #Anna")
fi
exec .venv/bin/python scripts/signgen_batch.py --out out/demo --render frames --frame-step 10 \
  --export bvh "${args[@]}"
