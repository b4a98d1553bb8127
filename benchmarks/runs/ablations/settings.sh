# The one setting each ablation changes (sourced by benchmarks/runs/ablations{,_anchored}/run.sh): sets the array
# `flags` of benchmarks/rl_from_clone.py for the ablation named $1, or exits for an unknown name.
case $1 in
  base) flags=() ;;
  expected) flags=(--actor-loss expected) ;;
  independent_critic) flags=(--critic-scope own) ;;
  no_hurl) flags=(--hurl-lambda 1.0) ;;
  *) echo "unknown ablation $1" >&2; exit 2 ;;
esac
