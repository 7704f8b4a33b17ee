#!/usr/bin/env bash
# The Python package (python/, maturin + PyO3): builds the wheel into target/wheels,
# installs it into .venv and runs its pytest suite. GTPCL_BIN (a built gtpcl binary) lets
# the client test start a real service; without it that test is skipped.
# Usage: scripts/python.sh [pytest args]
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
if ! $PY -c 'import maturin, pytest' 2>/dev/null; then
  .venv/bin/pip install --quiet --disable-pip-version-check maturin==1.16.0 pytest==8.4.2
fi
export CARGO_TARGET_DIR="$PWD/target/python"
.venv/bin/maturin build --release --locked --quiet -m python/Cargo.toml -i "$PY" -o target/wheels
wheel=$(ls -t target/wheels/gtpcl-*.whl | head -1)
.venv/bin/pip install --quiet --disable-pip-version-check --force-reinstall --no-deps "$wheel"
# Run from the root, not python/: the installed wheel must be imported, not the sources.
.venv/bin/pytest -q python/tests "$@"
