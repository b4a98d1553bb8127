# rl-zoo hyperparameters of SACHA (Lin & Ma, RA-L 2023), for `python -m sb3_sacha.cli.train --algo sacha --env ENV`.
#
# From the paper (Section VI-A): the 9 x 9 field of view (fov_size) with K = 3 slots (num_neighbors), HuRL's
#   lambda 0.1 and the shaping gamma 0.99 of Eq. 1 (env_kwargs; the TD discount is SACHA's gamma, 0.95), the
#   curriculum from 2 agents on 10 x 10 maps until maps exceed 100 x 100 or agents
#   exceed 72 (max_map_size, max_agents), obstacle densities from the triangular distribution on [0, 0.5] with mode
#   0.33 (density: null), 256 steps per episode (the paper's test limit on random maps).
# From the authors' environment (the paper is silent): vertex_conflicts lowest_index, the lowest-index of several
#   agents moving into one free cell enters (docs/environment.md).
# Not in the paper, chosen and tested on a 2-core Xeon (docs/benchmarks.md):
#   * POMAPF-v0: the reference task of benchmarks/learning.py (8 instances of 4 agents, 8 x 8 maps, density 0.15,
#     64 steps), 0.804 / 0.914 deterministic / stochastic success on 500 unseen instances after 300k agent-steps
#     (docs/benchmarks.md, "The paper's algorithm by default"), with the library defaults for the SAC settings (TD
#     discount 0.95, the paper's counterfactual actor loss and target actor, a quarter of the instances acting
#     greedily in rollouts (greedy_rollouts
#     0.25), learning rate 3e-4 -> 3e-5, batch 384 agent rows, buffer 1M, temperature auto_0.05 towards an annealed
#     target entropy) and the "compact" network preset ("paper" gives the authors' widths, slow on a CPU).
#   * the curriculum's promotion rule: success >= 0.9 over the last 100 counted episodes of a task (DHC's values),
#     + 1 agent / + 5 map cells per promotion (DHC's steps), at most 0.2 agents per map cell, 72 agent rows (so the
#     72-agent tasks fit), a new task layout every 4 x 256 steps; n_timesteps is a budget, not the paper's.
POMAPF-v0:
  n_timesteps: 300000
  policy: AttnPolicy
  policy_kwargs: "dict(preset='compact')"
  n_envs: 8
  env_kwargs:
    num_agents: 4
    map_size: 8
    density: 0.15
    max_episode_steps: 64
    vertex_conflicts: lowest_index

POMAPF-Curriculum-v0:
  n_timesteps: !!float 2e7
  policy: AttnPolicy
  policy_kwargs: "dict(preset='compact')"
  env_kwargs:
    num_rows: 72
    num_agents: 2
    map_size: 10
    density: null
    max_episode_steps: 256
    fov_size: 9
    num_neighbors: 3
    hurl_lambda: 0.1
    gamma: 0.99
    vertex_conflicts: lowest_index
  callback:
    - sb3_sacha.common.curriculum.CurriculumCallback:
        threshold: 0.9
        window: 100
        agent_step: 1
        size_step: 5
        max_agents: 72
        max_map_size: 100
        max_agent_density: 0.2
        verbose: 1
