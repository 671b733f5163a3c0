#!/bin/bash
# Paired fp32/bf16 check at the ci scale (minutes a run on 2 cores, where the medium scale takes hours);
# benchmarks/bf16_compare_ci.py compares the pairs. Runs from the repository root, wherever it is called from.
cd "$(dirname "$0")/.."
export PYTHONPATH=$PWD OMP_NUM_THREADS=1
for seed in 0 1 2; do
  for prec in bf16 fp32; do
    echo "=== seed $seed $prec $(date +%T)"
    python3 -m rgbdvs reproduce --scale ci --sets A --only A0,A1 --precision $prec --seeds $seed \
      --stages evaluate --out runs/bf16_check/out_$prec --quiet
  done
done
echo "=== done $(date +%T)"
