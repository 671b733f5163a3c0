#!/usr/bin/env bash
# Train a scale's runs one at a time from a queue file and commit each finished run as it lands,
# so that a session cut off mid-queue loses at most the run in progress.
#   scripts/run_queue.sh QUEUE [SCALE] [PRECISION]
# QUEUE holds one run per line: "<set> <model> <seed>" (e.g. "A A1 0"); '#' starts a comment.
# A run whose committed form (results/<scale>/runs/<tag>/manifest.json) exists is skipped; a file
# named PAUSE next to QUEUE holds the queue before the next run (the current one finishes).
# STOP_AT (anything `date -d` reads, e.g. STOP_AT=04:40): start no run that might not finish by then,
# judged by `python -m rgbdvs.pace` (+20 %): the epochs the committed runs of its model needed, at the
# speed of a few steps timed on this machine, and never less than its longest committed run (for a
# run left half-done under runs/, only the epochs it has left: `pace --set --seed`); a shorter run further down the queue
# that does fit goes first, and the queue stops when none fits.
# A run another machine left unfinished, saved under results/<scale>/partial/<tag>/ (rgbdvs.partial),
# is resumed from there; its landing commit deletes it.
# A run's precision is the plan's, PRECISION, except where the scale sets its own
# (rgbdvs.scales.Scale.precision_of: the converged scale trains W-Net in fp32, the converged_night
# scales every run).
# bf16 on a CPU without fast bfloat16 (no AMX/AVX512-BF16) runs on float32 kernels with bf16-rounded
# operands (rgbdvs.precision, about fp32's speed). Only torch's own kernels there
# (RGBDVS_BF16_KERNELS=native) are slow (A1 training at 96 px on an AVX2-only AMD EPYC: 1.2 samples/s):
# such runs are skipped unless ALLOW_SLOW_BF16=1, and the queue exits 3 when only they are left.
set -euo pipefail
queue=$1; scale=${2:-converged}; precision=${3:-bf16}
cd "$(dirname "$0")/.."
slow_bf16=0 rc=0
python3 -c "import sys, torch; from rgbdvs.precision import bf16_is_slow
sys.exit(10 if bf16_is_slow('cuda' if torch.cuda.is_available() else 'cpu') else 0)" || rc=$?
case $rc in
  0) ;; 10) slow_bf16=1 ;;
  *) echo "[queue] python3 could not import torch and rgbdvs (exit $rc): install environment.txt first" >&2; exit 2 ;;
esac
[ -n "${ALLOW_SLOW_BF16:-}" ] && slow_bf16=0
pause="$(dirname "$queue")/PAUSE"
while true; do
  pending=$(grep -v '^\s*#' "$queue" | while read -r set model seed; do
              [ -z "${set:-}" ] && continue
              [ -f "results/$scale/runs/${set}_${model}_seed${seed}/manifest.json" ] || echo "$set $model $seed"
            done)
  [ -z "$pending" ] && { echo "[queue] $(date -u +%FT%TZ) nothing left in $queue"; exit 0; }
  while [ -e "$pause" ]; do sleep 20; done
  next=""; refused=0; declare -A need_of=() precision_of=()  # asked once per model
  while read -r set model seed; do
    tag="${set}_${model}_seed${seed}"
    [ -n "${precision_of[$model]:-}" ] || precision_of[$model]=$(python3 -c \
      "from rgbdvs.scales import get_scale; print(get_scale('$scale').precision_of('$model', '$precision'))")
    if [ "${precision_of[$model]}" = bf16 ] && [ "$slow_bf16" = 1 ]; then
      refused=1; continue
    fi
    if [ -n "${STOP_AT:-}" ]; then
      # a run left half-done resumes from its last.pt: pace finds its folder (the one
      # reproduce resumes in) and times only its rest, so such a run is asked about on its own
      # (or one saved under results/<scale>/partial/ that reproduce adopts: rgbdvs.partial)
      key=$model
      { compgen -G "runs/$scale/train/$set/$model/seed$seed-*" || [ -f "results/$scale/partial/$tag/log.csv" ]; } \
        >/dev/null && key=$tag
      [ -n "${need_of[$key]:-}" ] || need_of[$key]=$(( 72 * $(python3 -m rgbdvs.pace --scale "$scale" \
        --model "$model" --precision "$precision" --set "$set" --seed "$seed" --verbose) ))  # s: min × 60 × 1.2
      need=${need_of[$key]}
      if (( $(date +%s) + need > $(date -d "$STOP_AT" +%s) )); then
        echo "[queue] $(date -u +%FT%TZ) $tag may take $(( need / 60 )) min, past STOP_AT=$STOP_AT; skipped"; continue
      fi
    fi
    next="$set $model $seed"; break
  done <<<"$pending"
  if [ -z "$next" ] && [ "$refused" = 1 ]; then
    echo "[queue] $(date -u +%FT%TZ) bf16 has no fast hardware here ($(grep -m1 'model name' /proc/cpuinfo 2>/dev/null | cut -d: -f2- | xargs)," \
         "no AMX/AVX512-BF16, no CUDA) and RGBDVS_BF16_KERNELS=native asks for torch's slow kernels: the pending bf16 runs" \
         "are not started; unset it for the float32-kernel emulation, or ALLOW_SLOW_BF16=1 runs them anyway" >&2; exit 3
  fi
  [ -z "$next" ] && { echo "[queue] $(date -u +%FT%TZ) no pending run fits before STOP_AT=$STOP_AT; stopping"; exit 0; }
  read -r set model seed <<<"$next"
  tag="${set}_${model}_seed${seed}"
  run_precision=${precision_of[$model]}
  echo "[queue] $(date -u +%FT%TZ) start $tag ($run_precision)"
  start=$(date +%s)
  python3 -m rgbdvs reproduce --scale "$scale" --precision "$precision" --sets "$set" --only "$model" \
      --seeds "$seed" --stages evaluate --quiet --wait
  echo "[queue] $(date -u +%FT%TZ) finished $tag in $(( $(date +%s) - start )) s"
  # how it ended (early stop, or the epoch cap first), from its manifest: rgbdvs.runs.stopping_note
  ended=$(python3 -c "import json, sys; from rgbdvs.runs import stopping_note
print(stopping_note(json.load(open(sys.argv[1]))))" "results/$scale/runs/$tag/manifest.json") || ended="ending not read"
  # with the run, the deletion of the partial state it resumed from, where one was committed
  paths=("results/$scale/runs/$tag")
  git ls-files --error-unmatch "results/$scale/partial/$tag" >/dev/null 2>&1 && paths+=("results/$scale/partial/$tag")
  for try in 1 2 3 4 5; do
    git add -A -- "${paths[@]}" && \
      git commit -q -m "results/$scale/runs/$tag: $model on set $set, seed $seed ($run_precision, $scale scale): $ended" -- "${paths[@]}" && break
    sleep 10
  done
done
