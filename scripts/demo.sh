#!/usr/bin/env bash
# Set up (if needed) and run the demo: a short self-play run on the 2D robot arena, ending
# with the run's path and a summary. Extra key=value arguments go to `spwrap run`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec ./.venv/bin/spwrap run env=arena sampler=uniform rounds=3 steps_per_round=4096 n_envs=4 "$@"
