#!/usr/bin/env bash
# Refresh requirements/dev.lock, the exact versions (with hashes) of everything that
# scripts/setup.sh installs, from requirements/dev.in and the pyproject files' ranges:
#
#     bash scripts/lock.sh                    # newest releases the ranges allow
#     bash scripts/lock.sh --upgrade-package mpe2   # extra arguments go to uv pip compile
#
# uv's resolver, for Linux x86_64 (manylinux 2.28) and Python 3.11 whatever machine runs it;
# the CPU build of torch comes from the local wheel directory (pip's find-links). Commit the
# lock with the change that needed it, after `bash scripts/test.sh` passed on it.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
links=${PIP_FIND_LINKS:-/opt/wheels}  # where the CPU build of torch lies
# The local packages are installed editable by setup.sh, with no hash to check.
local_pkgs=(spwrap)
for p in plugins/*/pyproject.toml; do
    local_pkgs+=("$(sed -n 's/^name = "\(.*\)"/\1/p' "$p" | head -1)")
done
no_emit=()
for n in "${local_pkgs[@]}"; do no_emit+=(--no-emit-package "$n"); done
./.venv/bin/uv pip compile requirements/dev.in --quiet --generate-hashes \
    --python-version 3.11 --python-platform x86_64-manylinux_2_28 \
    --find-links "$links" --custom-compile-command "bash scripts/lock.sh" \
    "${no_emit[@]}" -o requirements/dev.lock "$@"
echo "requirements/dev.lock: $(grep -c '^[a-z0-9].*==' requirements/dev.lock) packages"
