#!/usr/bin/env bash
# Set up, then run the whole test suite on two pytest-xdist workers, a module to a worker (docs/testing.md).
# Extra arguments go to pytest (e.g. -k generate); CYCLEMANIP_TEST_WORKERS=0 runs it in one process.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export MUJOCO_GL=${MUJOCO_GL:-egl}
exec .venv/bin/python -m pytest -q --durations=40 -n "${CYCLEMANIP_TEST_WORKERS:-2}" --dist loadfile \
  --no-loadscope-reorder "$@"
