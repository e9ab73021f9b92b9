#!/usr/bin/env bash
# Create (or update) the project's virtual environment and install the project into it with
# the pinned versions of a constraints file. Safe to run again.
#
#   bash setup.sh              # .venv: the project, its tests, Ray and the SB3 example
#   bash setup.sh benchmarl    # .venv-benchmarl: the BenchMARL extra (torchrl 0.11)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
PYTHON=${PYTHON:-python3}
case "${1:-main}" in
  main) VENV=.venv; CONSTRAINTS=constraints.txt; EXTRAS="test,ray,examples" ;;
  benchmarl) VENV=.venv-benchmarl; CONSTRAINTS=constraints-benchmarl.txt; EXTRAS="test,benchmarl" ;;
  *) echo "setup.sh: unknown environment '$1' (main or benchmarl)" >&2; exit 2 ;;
esac
if [ ! -x "$VENV/bin/python" ]; then
  "$PYTHON" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install --quiet --upgrade pip
# torch first, exactly the pinned CPU build, so nothing later resolves to a CUDA wheel
"$VENV/bin/python" -m pip install --quiet -c "$CONSTRAINTS" "torch==2.13.0"
"$VENV/bin/python" -m pip install --quiet -c "$CONSTRAINTS" -e ".[$EXTRAS]"
