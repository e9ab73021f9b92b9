#!/usr/bin/env bash
# Create (or update) the project's virtual environment at .venv and install the project
# into it with the pinned versions of constraints.txt. Safe to run again.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
PYTHON=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip
# torch first, exactly the pinned CPU build, so nothing later resolves to a CUDA wheel
.venv/bin/python -m pip install --quiet -c constraints.txt "torch==2.13.0"
.venv/bin/python -m pip install --quiet -c constraints.txt -e ".[test]"
