#!/bin/bash
# The ablations of docs/results.md ("Ablations in the shipped RL regime"): SACHA's own training from the imitation
# model that the shipped `sacha`'s RL phase started from (the relative_distance clone of PIBT + swap, in the git
# history at ebdaf6c), in that phase's regime (the mixed pool, the KL anchor to the clone held at 0.3, the temperature
# aiming at 0.1 nats), for the same agent-steps, one setting changed per run; then the paper's protocol (sampled,
# first 10 files). One torch / numba thread each. Resumable: run it again to continue a run past its --hours.
# Usage: benchmarks/runs/ablations_anchored/run.sh NAME [HOURS] [SEED]
#   NAME: base, expected, independent_critic, no_hurl; SEED: the training seed (0 by default, in the folder NAME;
#   another in NAME_trainseedSEED, its protocol file named the same way)
export NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1
R=benchmarks/runs/ablations_anchored
PY=.venv/bin/python
CLONE=$R/clone.zip
TOTAL=4000000  # agent-steps of each run (about 2,650 gradient steps on the pool's 752 rows), the actor from the 500th
name=$1
seed=${3:-0}
source benchmarks/runs/ablations/settings.sh "$name"
[[ $seed =~ ^[0-9]+$ ]] || { echo "SEED $seed: must be a whole number" >&2; exit 2; }
[ "$seed" = 0 ] || name=${name}_trainseed$seed
[ -s $CLONE ] || git show ebdaf6c:sb3_sacha/data/models/sacha.zip > $CLONE || exit 1
mkdir -p $R/$name
steps() { [ -f $R/$name/progress.csv ] && tail -1 $R/$name/progress.csv | cut -d, -f2 || echo 0; }
if [ "$(steps)" -lt $TOTAL ]; then
  [ -f $R/$name/checkpoint.zip ] && from=() || from=(--clone $CLONE --anchor-start 0.3 --anchor-end 0.3 --target-entropy 0.1)
  $PY benchmarks/rl_from_clone.py "${from[@]}" --out $R/$name --pool mixed --total $TOTAL --actor-delay 500 \
    --hours ${2:-1.5} --checkpoint-minutes 5 --threads 1 --seed $seed "${flags[@]}" >> $R/$name/train.log 2>&1 || exit 1
fi
# benchmark only a finished run (its last checkpoint holds --total agent-steps)
[ "$(steps)" -ge $TOTAL ] || { echo "$name: $(steps) of $TOTAL agent-steps, not finished"; exit 0; }
$PY -m sb3_sacha.cli benchmark --quiet --policy $R/$name/checkpoint.zip --scen-files 10 \
  --out benchmarks/results/ablation_anchored_${name}_10files.json >> $R/$name/benchmark.log 2>&1
