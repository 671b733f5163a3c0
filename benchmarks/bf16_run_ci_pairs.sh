#!/bin/bash
# Paired fp32/bf16 check at the ci scale (minutes a run on 2 cores, where the medium scale takes hours):
# A0 and A1 of set A, seeds 0-2, each precision in its own results and scratch folders, one torch
# thread a job; benchmarks/bf16_compare_ci.py compares the pairs. Runs from the repository root.
cd "$(dirname "$0")/.."
for prec in bf16 fp32; do
  out=runs/bf16_check/out_$prec
  echo "=== $prec $(date +%T)"
  python3 -m snakemake --cores 2 $(for m in A0 A1; do for s in 0 1 2; do echo "$out/ci/runs/A_${m}_seed$s/manifest.json"; done; done) \
    --config results=$out scratch=runs/bf16_check/scratch_$prec threads=1 "precision={ci: $prec, default: fp32}" \
    "seeds={ci: {A0: [0, 1, 2], A1: [0, 1, 2]}}" --quiet
done
echo "=== done $(date +%T)"
