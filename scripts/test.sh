#!/usr/bin/env bash
# Set up (if needed), check the house rules (ruff lint and format, mypy) and run the default
# test suite. Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
py=./.venv/bin/python
$py -m ruff check --no-cache src plugins tests examples bench scripts docs
$py -m ruff format --no-cache --check src plugins tests examples bench scripts docs
$py -m mypy
# In parallel on every core (pytest-xdist): the tests share no file, port or process.
exec $py -m pytest -q -n auto "$@"
