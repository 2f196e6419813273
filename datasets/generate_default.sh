#!/usr/bin/env bash
# Regenerates the bundled default objects byte for byte (see datasets/README.md):
#   bash datasets/generate_default.sh [OUT]     (OUT defaults to datasets/default)
# Each object is a pure function of (category, seed, index); set FLEXBENCH to the command if it is not on PATH.
set -euo pipefail
out="${1:-$(dirname "$0")/default}"
flexbench="${FLEXBENCH:-flexbench}"
gen() { "$flexbench" objects generate --out "$out" "$@"; }

# train: one drawer cabinet, one microwave, one dishwasher (seed 1)
gen --category cabinet --seed 1 --n 1
gen --category microwave --seed 1 --n 1
gen --category dishwasher --seed 1 --n 1

# test: the shape of the paper's split (seed 2)
gen --category cabinet --seed 2 --n 3
gen --category trashcan --seed 2 --n 3
gen --category microwave --seed 2 --n 4
gen --category dishwasher --seed 2 --n 3
