#!/bin/bash
# A source variant for an A/B inside one lent-GPU call (compare only within one machine):
#   bash experiments/gpu/variant.sh NAME REF     # here: REF's src/ into gpu_carry/variants/NAME (about 5 MB)
# then carry gpu_carry/variants/NAME and, on the GPU machine, after `source experiments/gpu/setup.sh`:
#   python3 experiments/bench/bench_geometry.py ... --out $OUT/main.md                                # the tree's src
#   PYTHONPATH=gpu_carry/variants/NAME/src:$PYTHONPATH python3 experiments/bench/bench_geometry.py ... --out $OUT/NAME.md
# The experiments' scripts come from the tree either way; only the package differs.
set -euo pipefail
name=$1 ref=$2
rm -rf "gpu_carry/variants/$name" && mkdir -p "gpu_carry/variants/$name"
git archive "$ref" src/xhand_mjx | tar -x -C "gpu_carry/variants/$name"
echo "gpu_carry/variants/$name/src: $(git rev-parse --short "$ref") ($(du -sh "gpu_carry/variants/$name" | cut -f1))"
