# rl-zoo hyperparameters of SACHA with every option at the paper's literal form (Lin & Ma, RA-L 2023), for
# `python -m sb3_sacha.cli.train --algo sacha --env ENV -conf zoo_configs/sacha_paper.yml`. Python equivalent and
# measured result: docs/algorithm.md, "The paper-literal configuration".
#
# The paper's form, where the library's defaults depart from it (docs/algorithm.md, "Departures"):
#   * one TD discount, gamma 0.99, the same as the shaping gamma of Eq. 1 (the default TD discount is 0.95);
#   * a constant temperature alpha; the paper gives none, 0.01 here (the default learns it, auto_0.05);
#   * a single critic (n_critics 1; the default keeps twin critics and their min);
#   * the critic reads the members' own observations (critic_observation members);
#   * every agent samples in rollouts (greedy_rollouts 0);
#   * the heuristic channel normalised as in the authors' code (heuristic_norm global; the paper does not fix it);
#   * the attended tokens summed, without the residual connection and LayerNorm the default keeps around the
#     attention (attention_residual False; learning needs them, docs/algorithm.md);
#   * a GRU memory per slot with one GRU for all slots (slot_memory every_slot, slot_memory_weights shared; the default
#     gives the neighbour slots a second GRU, docs/algorithm.md).
# Already the paper's form by default: the counterfactual actor loss (Eq. 5-6), the target actor in Eq. 3, 1-step TD
#   targets.
# Not fixed by the paper, kept from the defaults: the "compact" network widths ("paper" gives the authors' widths, slow
#   on a CPU), learning rate 3e-4 -> 3e-5, batch 384 agent rows, buffer 1M, vertex_conflicts lowest_index (the
#   authors' environment), the curriculum's promotion rule of sacha.yml.
POMAPF-v0:
  n_timesteps: 300000
  policy: AttnPolicy
  policy_kwargs: "dict(preset='compact', n_critics=1, critic_observation='members', target_actor=True, features_extractor_kwargs=dict(slot_memory='every_slot', slot_memory_weights='shared', attention_residual=False))"
  n_envs: 8
  gamma: 0.99
  ent_coef: 0.01
  greedy_rollouts: 0.0
  actor_loss: counterfactual
  env_kwargs:
    num_agents: 4
    map_size: 8
    density: 0.15
    max_episode_steps: 64
    vertex_conflicts: lowest_index
    heuristic_norm: global

POMAPF-Curriculum-v0:
  n_timesteps: !!float 2e7
  policy: AttnPolicy
  policy_kwargs: "dict(preset='compact', n_critics=1, critic_observation='members', target_actor=True, features_extractor_kwargs=dict(slot_memory='every_slot', slot_memory_weights='shared', attention_residual=False))"
  gamma: 0.99
  ent_coef: 0.01
  greedy_rollouts: 0.0
  actor_loss: counterfactual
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
    heuristic_norm: global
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
