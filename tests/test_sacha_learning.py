"""The small learning tasks: one agent on empty 8 x 8 maps, then a small team, solved by the deterministic policy."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_sacha import SACHA, AgentVecEnv
from sb3_sacha.envs import make_pomapf
from sb3_sacha.evaluation.runner import rollout


def single_agent_venv(seed: int) -> AgentVecEnv:
    venv = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=1, map_size=8, density=0.0, max_episode_steps=32)
                        for _ in range(8)])
    venv.seed(seed)
    return venv


@pytest.mark.slow
def test_one_agent_on_empty_maps_is_solved_with_library_defaults_but_a_smaller_batch() -> None:
    """Every setting the library's default but the batch, 128 agent rows instead of 384 (see the next test).

    Measured with this test's code on a 2-core AMD EPYC (2026-12-21): 1.00 of 40 unseen episodes with seeds 0 and 1,
    500 gradient steps, 85 s (the default batch: 212 s, beside another job).
    """
    model = SACHA("AttnPolicy", single_agent_venv(0), seed=0, batch_size=128).learn(6_000)
    venv = single_agent_venv(1234)  # unseen instances
    obs, state = venv.reset(), None
    starts = np.ones(venv.num_envs, dtype=bool)
    successes: list[bool] = []
    while len(successes) < 40:
        actions, state = model.predict(obs, state, starts, deterministic=True)
        obs, _, starts, infos = venv.step(actions)
        successes += [info["episode_metrics"]["success"] for info in infos if "episode_metrics" in info]
    assert np.mean(successes) >= 0.95


def small_team_venv(instances: int, seed: int) -> AgentVecEnv:
    venv = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=2, map_size=6, density=0.1, max_episode_steps=24)
                        for _ in range(instances)])
    venv.seed(seed)
    return venv


@pytest.mark.slow
def test_a_small_team_learns_to_reach_its_goals_with_library_defaults_but_a_smaller_batch() -> None:
    """6 instances of 2 agents on 6 x 6 maps of density 0.1, 24 steps; every setting the library's default but the
    batch, 128 agent rows instead of 384, which makes each gradient step about three times cheaper.

    Measured with this test's code on a 2-core AMD EPYC (2026-12-21): 0.74 and 0.70 of 100 unseen instances solved
    (deterministic) after 20k agent-steps with seeds 0 and 1, 1,501 gradient steps, 249 s; the untrained policy
    solves 0.00-0.01. With the default batch of 384: 0.82 (`benchmarks/learning.py --task small --steps 20000
    --instances 6`, an earlier measurement), 794 s here beside another job. With half the gradient steps (12k
    agent-steps, or 12 instances) 0.43-0.48.
    """
    model = SACHA("AttnPolicy", small_team_venv(6, 0), seed=0, batch_size=128)
    untrained = np.mean([episode.env_metrics["success"] for episode in rollout(small_team_venv(100, 4321), model)])
    model.learn(20_000)
    trained = np.mean([episode.env_metrics["success"] for episode in rollout(small_team_venv(100, 4321), model)])
    assert trained >= 0.6 and untrained <= 0.2, (untrained, trained)
