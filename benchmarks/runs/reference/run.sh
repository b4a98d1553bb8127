#!/bin/bash
# The reference-task runs of docs/benchmarks.md ("The paper's algorithm by default"): one torch / numba thread each,
# side by side. Usage: benchmarks/runs/reference/run.sh [NAME ...] (default: the first three); one name at a time
# runs them one after another: for n in A B; do benchmarks/runs/reference/run.sh $n; done
R=benchmarks/runs/reference
PY=.venv/bin/python
PAPER='{"gamma": 0.99, "ent_coef": 0.01, "greedy_rollouts": 0.0, "policy_kwargs": {"n_critics": 1, "critic_observation": "members", "features_extractor_kwargs": {"attention_residual": false, "slot_memory": "every_slot", "slot_memory_weights": "shared"}}}'
SPLIT='{"policy_kwargs": {"features_extractor_kwargs": {"slot_memory": "every_slot", "slot_memory_weights": "split"}}}'
run() {  # name policy kwargs env_kwargs [seed]; THREADS=2 for a run alone on the machine (default 1)
  export NUMBA_NUM_THREADS=${THREADS:-1} OMP_NUM_THREADS=${THREADS:-1}
  /usr/bin/time -f "%e s wall, %U s user" $PY benchmarks/learning.py --task reference --policy $2 --steps 300000 \
    --eval-every 50000 --threads ${THREADS:-1} --seed ${5:-0} --kwargs "$3" --env-kwargs "$4" --save $R/$1.zip > $R/$1.log 2>&1
  $PY benchmarks/learning.py --task reference --load $R/$1.zip --episodes 500 --threads ${THREADS:-1} --env-kwargs "$4" >> $R/$1.log 2>&1
}
names=("$@")
[ ${#names[@]} -eq 0 ] && names=(attn_paper_defaults comm_paper_defaults attn_paper_literal)
for name in "${names[@]}"; do
  case $name in
    attn_paper_defaults) run $name AttnPolicy '{}' '{}' & ;;
    comm_paper_defaults) run $name AttnCommPolicy '{}' '{}' & ;;
    attn_paper_literal) run $name AttnPolicy "$PAPER" '{"heuristic_norm": "global"}' & ;;
    attn_split_memory) run $name AttnPolicy "$SPLIT" '{}' & ;;
    attn_split_memory_seed1) run $name AttnPolicy "$SPLIT" '{}' 1 & ;;
    comm_split_memory) run $name AttnCommPolicy "$SPLIT" '{}' & ;;
    attn_paper_defaults_seed1) run $name AttnPolicy '{}' '{}' 1 & ;;
    attn_batch512) run $name AttnPolicy '{"batch_size": 512}' '{}' & ;;
    attn_batch512_seed1) run $name AttnPolicy '{"batch_size": 512}' '{}' 1 & ;;
    attn_actor_lr3) run $name AttnPolicy '{"actor_lr_scale": 3}' '{}' & ;;
    attn_tau02) run $name AttnPolicy '{"tau": 0.02}' '{}' & ;;
    attn_defaults_seed2) run $name AttnPolicy '{}' '{}' 2 & ;;
    attn_defaults_seed3_2threads) THREADS=2 run $name AttnPolicy '{}' '{}' 3 & ;;  # alone on the machine
    attn_batch512_freq2) run $name AttnPolicy '{"batch_size": 512, "train_freq": 2}' '{}' & ;;
    comm_batch512_freq2) run $name AttnCommPolicy '{"batch_size": 512, "train_freq": 2}' '{}' & ;;
    attn_batch384) run $name AttnPolicy '{"batch_size": 384}' '{}' & ;;
    comm_batch384) run $name AttnCommPolicy '{"batch_size": 384}' '{}' & ;;
    attn_batch384_seed1) run $name AttnPolicy '{"batch_size": 384}' '{}' 1 & ;;
    comm_batch384_seed1) run $name AttnCommPolicy '{"batch_size": 384}' '{}' 1 & ;;
    attn_samples8) run $name AttnPolicy '{"actor_samples": 8}' '{}' & ;;
    attn_samples8_seed3) run $name AttnPolicy '{"actor_samples": 8}' '{}' 3 & ;;
    comm_samples8) run $name AttnCommPolicy '{"actor_samples": 8}' '{}' & ;;
    comm_batch512) run $name AttnCommPolicy '{"batch_size": 512}' '{}' & ;;
    # docs/results.md, "Ablations from scratch on the reference task": one paper component changed per run
    attn_independent_critic) run $name AttnPolicy '{"policy_kwargs": {"critic_scope": "own"}}' '{}' & ;;
    attn_no_hurl) run $name AttnPolicy '{}' '{"hurl_lambda": 1.0}' & ;;
    attn_k1) run $name AttnPolicy '{}' '{"num_neighbors": 1}' & ;;
    attn_expected) run $name AttnPolicy '{"actor_loss": "expected"}' '{}' & ;;
  esac
done
wait
