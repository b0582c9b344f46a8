#!/usr/bin/env bash
# The main job on the built-in paper scenario: set up whatever is missing,
# validate the paper team, and write its desired positions along the ellipse
# (reference weights, no fitted plan yet) to out/paper/.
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
echo "outputs in $out/: scenario.toml, positions.csv, positions.npz, positions_alpha_0.5.csv"
