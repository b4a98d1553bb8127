#!/bin/bash
# The ablations of docs/results.md ("Ablations"): SACHA's own training continued from the same PIBT clone
# (benchmarks/runs/sacha_warm_start) for the same agent-steps, one setting changed per run, then the paper's protocol
# (sampled, first 10 files). One torch / numba thread each. Resumable: run it again to continue a run past its --hours.
# Usage: benchmarks/runs/ablations/run.sh NAME [HOURS]   (NAME: base, expected, independent_critic, no_hurl)
export NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1
R=benchmarks/runs/ablations
PY=.venv/bin/python
CLONE=benchmarks/runs/sacha_warm_start/checkpoint.zip
TOTAL=2000000  # agent-steps of each run: 2,777 gradient steps on the pool's 360 agents, the actor training from 500
name=$1
source benchmarks/runs/ablations/settings.sh "$name"
mkdir -p $R/$name
steps() { [ -f $R/$name/progress.csv ] && tail -1 $R/$name/progress.csv | cut -d, -f2 || echo 0; }
if [ "$(steps)" -lt $TOTAL ]; then
  [ -f $R/$name/checkpoint.zip ] && from=() || from=(--clone $CLONE)
  $PY benchmarks/rl_from_clone.py "${from[@]}" --out $R/$name --total $TOTAL --actor-delay 500 --hours ${2:-1.5} \
    --threads 1 "${flags[@]}" >> $R/$name/train.log 2>&1 || exit 1
fi
# benchmark only a finished run (its last checkpoint holds --total agent-steps)
[ "$(steps)" -ge $TOTAL ] || { echo "$name: $(steps) of $TOTAL agent-steps, not finished"; exit 0; }
$PY -m sb3_sacha.cli benchmark --quiet --policy $R/$name/checkpoint.zip --scen-files 10 \
  --out benchmarks/results/ablation_${name}_10files.json >> $R/$name/benchmark.log 2>&1
