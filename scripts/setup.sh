#!/usr/bin/env bash
# Make the project-local virtual environment .venv and install into it exactly what
# requirements/dev.lock says (every version and hash; bash scripts/lock.sh refreshes it), then
# spwrap and every pack under plugins/ (the env packs, and backends such as spwrap_sb3_contrib
# and spwrap_jax) editable, with no dependency of their own resolved. Safe to run again: a
# stamp of the lock and the pyproject files skips it when nothing changed.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
lock=requirements/dev.lock
if [ ! -x .venv/bin/python ]; then
    "$PY" -m venv .venv
fi
stamp=.venv/.spwrap-setup
want=$(cat "$lock" pyproject.toml plugins/*/pyproject.toml scripts/setup.sh | sha256sum | cut -d' ' -f1)
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
    exit 0
fi
# pip, less the one warning a machine whose pip config names local index folders prints for
# every package those folders lack (PyPI serves it: nothing is wrong).
noise="^WARNING: Location '[^']*' is ignored: it is neither a file nor a directory\.$"
pip() { ./.venv/bin/python -m pip --disable-pip-version-check -q "$@" 2> >(grep -v "$noise" >&2); }
# One package's entry of the lock (its line and its hash lines), for installing it first.
entry() { awk -v p="$1==" 'index($0, p) == 1 {on = 1; print; next} on && /^ / {print; next} {on = 0}' "$lock"; }
# The locked pip, then the CPU build of torch before anything that depends on it (an
# unlocked torch, or stable-baselines3 installed first, would pull a multi-GB CUDA build).
pip install --require-hashes --no-deps -r <(entry pip)
pip install --require-hashes --no-deps -r <(entry torch)
pip install --require-hashes --no-deps -r "$lock"
plugins=()
for p in plugins/*/; do plugins+=(-e "$p"); done
pip install --no-deps --no-build-isolation -e . "${plugins[@]}"
# Every installed package's requirements are met by what the lock installed.
./.venv/bin/python -m pip check >/dev/null || { ./.venv/bin/python -m pip check; exit 1; }
echo "$want" > "$stamp"
