#!/usr/bin/env bash
# Set up (if needed) and run the demo: a short self-play run on the 2D robot arena, then the
# gauntlet of its first and last versions (their win rates against a random policy and the
# pack's scripted bots: what was learned, in absolute terms). Extra key=value arguments go
# to `spwrap run`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
run_dir="runs/demo-$(date -u +%Y%m%dT%H%M%SZ)"
for arg in "$@"; do
  case "$arg" in run_dir=*) run_dir="${arg#run_dir=}" ;; esac
done
args=(env=arena sampler=uniform rounds=3 steps_per_round=10000 n_envs=4)
case " $* " in *" run_dir="*) ;; *) args+=("run_dir=$run_dir") ;; esac
./.venv/bin/spwrap run "${args[@]}" "$@"
echo
echo "What the first and the last versions do against fixed references (spwrap gauntlet):"
exec ./.venv/bin/spwrap gauntlet "$run_dir" every=3 episodes=10
