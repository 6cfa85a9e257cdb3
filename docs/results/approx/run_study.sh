#!/bin/bash
# The approximate-equivariance study of docs/limitations.md: raw (--symmetrize none) CoM momentum of four nearly
# symmetric robots, 4 models, equal optimizer-step budget. One process per training fraction (run two at once),
# seeds outermost so that an interrupted process leaves whole seeds of every robot; resumable (finished runs are
# skipped). Usage, from the repository root: docs/results/approx/run_study.sh FRACTION [MAX_EPOCHS] [SEEDS]
# then: python docs/results/approx/study.py runs/approx2/com-*-f*
set -eu
F=$1; ME=${2:-600}; SEEDS=${3:-3}
PY=${PYTHON:-python}
for S in $(seq 1 "$SEEDS"); do
  for R in hyq baxter anymal_c atlas; do
    echo "=== $R f$F seeds<$S start $(date +%T) $(uptime)"
    nice -n 10 env OMP_NUM_THREADS=1 "$PY" -m morphsym experiment com \
      --robot "$R" --symmetrize none --models mlp,mlp-aug,emlp,rpp --hidden 128 --fractions "$F" --seeds "$S" \
      --samples 10000 --budget steps --max-epochs "$ME" --patience 120 --jobs 1 --no-progress \
      --out "runs/approx2/com-$R-f$F"
  done
done
