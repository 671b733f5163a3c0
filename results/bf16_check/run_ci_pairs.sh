#!/bin/bash
# Paired fp32/bf16 check at the ci scale (the medium run could not finish on the loaded machine).
cd /work/wt-speed
export PYTHONPATH=$PWD OMP_NUM_THREADS=1
for seed in 0 1 2; do
  for prec in bf16 fp32; do
    echo "=== seed $seed $prec $(date +%T)"
    python3 -m rgbdvs reproduce --scale ci --sets A --only A0,A1 --precision $prec --seeds $seed \
      --stages evaluate --out runs/bf16_check/out_$prec --quiet
  done
done
echo "=== done $(date +%T)"
