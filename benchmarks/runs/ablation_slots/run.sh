#!/bin/bash
# K = 1 against K = 3 at crowd scale (docs/results.md, "K = 1 against K = 3 at crowd scale"): a PIBT clone from
# scratch whose observation holds K slots, DAgger on the crowd pool, beta annealed 1 -> 0.2 over 2M agent-steps, a
# checkpoint every 5 minutes; then the sampled protocol on the first 10 files. One torch / numba thread.
# Usage: benchmarks/runs/ablation_slots/run.sh K [HOURS]   (K: 1 or 3; the measured arms ran 0.58 h side by side)
export NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1
K=${1:?usage: run.sh K [HOURS]}
R=benchmarks/runs/ablation_slots/k$K
PY=.venv/bin/python
$PY -u benchmarks/warm_start.py --out $R --num-neighbors $K --hours ${2:-0.58} --checkpoint-minutes 5 --threads 1 \
  --schedule 2000000 --seed 0 >> $R/train.log 2>&1 || exit 1
$PY -m sb3_sacha.cli benchmark --quiet --policy $R/checkpoint.zip --num-neighbors $K --scen-files 10 --seed 0 \
  --out benchmarks/results/ablation_slots_k${K}_10files.json >> $R/benchmark.log 2>&1
