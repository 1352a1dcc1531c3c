#!/usr/bin/env bash
# Make the project-local virtual environment .venv and install spwrap, every pack under plugins/
# (the env packs, and backends such as spwrap_sb3_contrib) and the test tools into it. Safe to
# run again: it only installs what is missing or changed.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
    "$PY" -m venv .venv
fi
stamp=.venv/.spwrap-setup
want=$(cat pyproject.toml plugins/*/pyproject.toml scripts/setup.sh | sha256sum | cut -d' ' -f1)
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
    exit 0
fi
pip="./.venv/bin/python -m pip --disable-pip-version-check -q"
$pip install --upgrade pip >/dev/null
# The CPU build of torch first: anything that depends on torch installed before it would
# pull a multi-GB CUDA build.
$pip install "torch==2.13.0"
plugins=()
for p in plugins/*/; do plugins+=(-e "$p"); done
$pip install -e ".[dev,ray,onnx,docs]" "${plugins[@]}"
echo "$want" > "$stamp"
