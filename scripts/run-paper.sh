#!/usr/bin/env bash
# The main job on the built-in paper scenario: set up whatever is missing,
# then `dcdc run paper`: validate the team, certify its bounds and compute
# alpha_min, fit and certify the plan, simulate every vehicle under IOFL, fly
# the plan over MAVLink on a loopback harness, and write the report, all into
# out/paper/ (or the folder given as the first argument). Exit status 1 when
# the plan is not certified or an assumption broke.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
# The interpreter setup.sh installed into runs the job (`python -m dcdc` is
# the `dcdc` command), so it works whether or not its commands are on PATH.
PYTHON=${PYTHON:-python3}
export PYTHON
scripts/setup.sh
out=${1:-out/paper}
exec "$PYTHON" -m dcdc run paper -o "$out"
