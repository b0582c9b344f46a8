#!/usr/bin/env bash
# The main job on the built-in paper scenario: set up whatever is missing,
# validate the paper team, write its desired positions along the ellipse,
# and fit plans (the paper team from random weights, and the gap passage)
# into out/paper/.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
scripts/setup.sh
out=${1:-out/paper}
mkdir -p "$out"
dcdc validate paper
dcdc scenario paper -o "$out/scenario.toml"
dcdc positions paper --times 0:60:0.5 -o "$out/positions.csv"
dcdc positions paper --times 0:60:0.5 -o "$out/positions.npz"
dcdc positions paper --times 0:60:0.5 --alpha 0.5 -o "$out/positions_alpha_0.5.csv"
dcdc plan paper --start random --seed 1 -o "$out/plan.npz"
dcdc certify "$out/plan.npz" --json > "$out/certificate.json"
dcdc certify "$out/plan.npz"
dcdc simulate "$out/plan.npz" -o "$out/simulation.npz" --figures "$out/figures"
dcdc plan examples/gap.toml -o "$out/gap_plan.npz"
dcdc certify "$out/gap_plan.npz"
echo "outputs in $out/: scenario.toml, positions.csv, positions.npz, positions_alpha_0.5.csv,"
echo "  plan.npz (the paper team fitted from random weights) and its certificate.json,"
echo "  gap_plan.npz (the gap passage), simulation.npz (the plan flown under IOFL)"
echo "  and figures/ (formation, quadcopter 6's x, y, thrust and rotor speeds, weights, distances)"
