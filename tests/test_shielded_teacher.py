"""The shielded teacher of the planner warm start (``ShieldedTeacher``, beyond the paper): a frozen copy of a trained
policy executed through a CS-PIBT shield labels the learner's states, so DAgger distils the shield into the actor."""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np
import pytest
import torch as th

from sb3_sacha import SACHA, AgentVecEnv
from sb3_sacha.baselines.shield import ShieldedPolicy
from sb3_sacha.envs import make_pomapf
from sb3_sacha.envs.config import STAY
from sb3_sacha.sacha.imitation import DAggerSettings, FrozenTeacher, ShieldedTeacher

SMALL = {"features_extractor_kwargs": {"features_dim": 32, "channels": 8, "num_heads": 2}}


def venv(agents: int, size: int, instances: int = 2, steps: int = 16) -> AgentVecEnv:
    env = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=agents, map_size=size, density=0.0,
                                           max_episode_steps=steps) for _ in range(instances)])
    env.seed(0)
    return env


def parameters(module: th.nn.Module) -> list[th.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def assert_labels_follow(teacher: FrozenTeacher, reference: Callable[..., tuple[np.ndarray, Any]], env: AgentVecEnv) -> None:
    """Assert that ``teacher``'s labels and memory equal ``reference(obs, state, episode_start)``'s, the reference's
    state carried by the caller, over 10 steps of random actions that pass episode restarts (torch seeded alike)."""
    obs, state = env.reset(), None
    episode_start = np.ones(env.num_envs, dtype=bool)
    rng = np.random.default_rng(0)
    restarts = 0
    for step in range(10):
        th.manual_seed(step)
        labels, returned = teacher.predict(obs, None, episode_start, deterministic=True)
        th.manual_seed(step)
        expected, state = reference(obs, state, episode_start)
        assert returned is None
        np.testing.assert_array_equal(labels, expected)
        np.testing.assert_allclose(teacher.state, state)
        obs, _, dones, _ = env.step(rng.integers(0, 5, env.num_envs))
        episode_start = dones.astype(bool)
        restarts += int(episode_start.sum())
    assert restarts  # the comparison covered a memory zeroed at a new episode


def test_the_teacher_is_a_frozen_copy_the_warm_start_does_not_train() -> None:
    env = venv(agents=4, size=6)
    model = SACHA("AttnPolicy", env, seed=0, policy_kwargs=SMALL)
    teacher = ShieldedTeacher(model, env, seed=0)
    before_teacher, before_actor = parameters(teacher.policy), parameters(model.actor)
    model.pretrain(80, expert=teacher, settings=DAggerSettings(batch_size=16, learning_rate=1e-2))
    assert any(not th.equal(a, b) for a, b in zip(before_actor, model.actor.parameters()))  # the learner moved
    assert all(th.equal(a, b) for a, b in zip(before_teacher, teacher.policy.parameters()))  # its teacher did not
    assert not any(p.requires_grad for p in teacher.policy.parameters())
    learner = {p.data_ptr() for p in model.policy.parameters()}
    assert not any(p.data_ptr() in learner for p in teacher.policy.parameters())


def test_labels_are_the_shields_actions_with_the_teachers_memory_carried() -> None:
    env = venv(agents=6, size=5, steps=6)
    model = SACHA("AttnPolicy", env, seed=0, policy_kwargs=SMALL)
    teacher = ShieldedTeacher(model, env, shield="pibt_swap_patient_eager", seed=3)
    reference = ShieldedPolicy(teacher.policy, env, seed=3, swap=True, patience=1, eager=True)
    assert_labels_follow(teacher, partial(reference.predict, deterministic=False), env)


def off_goal_stays(teacher: ShieldedTeacher, env: AgentVecEnv) -> int:
    obs = env.reset()
    episode_start = np.ones(env.num_envs, dtype=bool)
    stays = 0
    for _ in range(12):
        labels, _ = teacher.predict(obs, None, episode_start)
        on_goal = np.concatenate([view.on_goal for view in env.instance_views()])
        stays += int(((labels == STAY) & ~on_goal).sum())
        obs, _, dones, _ = env.step(labels)
        episode_start = dones.astype(bool)
    return stays


def test_the_eager_teachers_lone_agents_never_wait_off_their_goals() -> None:
    # one agent per empty map always has a free move, so the eager shield drops every stay the policy samples
    env = venv(agents=1, size=8, instances=8, steps=40)
    model = SACHA("AttnPolicy", env, seed=0, policy_kwargs=SMALL)
    assert off_goal_stays(ShieldedTeacher(model, env, shield="pibt_eager", seed=0), env) == 0
    assert off_goal_stays(ShieldedTeacher(model, env, shield="pibt", seed=0), env) > 0  # the plain shield keeps them


def test_bad_teachers_are_refused() -> None:
    env = venv(agents=2, size=5)
    model = SACHA("AttnPolicy", env, seed=0, policy_kwargs=SMALL)
    with pytest.raises(ValueError, match="unknown shield 'bogus'"):
        ShieldedTeacher(model, env, shield="bogus")
    with pytest.raises(ValueError, match="needs a shield"):
        ShieldedTeacher(model, env, shield=None)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="SACHA model or policy"):
        ShieldedTeacher(object(), env)


@pytest.mark.parametrize("sample", [False, True])
def test_a_frozen_teachers_labels_are_the_policys_own_actions_with_its_memory_carried(sample: bool) -> None:
    env = venv(agents=5, size=6, steps=6)
    model = SACHA("AttnPolicy", env, seed=0, policy_kwargs=SMALL)
    teacher = FrozenTeacher(model, sample=sample)
    # the teacher is asked for the argmax: with sample=True it still samples
    assert_labels_follow(teacher, partial(model.policy.predict, deterministic=not sample), env)


def test_a_frozen_teacher_samples_rather_than_takes_the_argmax() -> None:
    env = venv(agents=8, size=8, instances=4)
    model = SACHA("AttnPolicy", env, seed=0, policy_kwargs=SMALL)  # untrained: nearly uniform action distributions
    obs = env.reset()
    start = np.ones(env.num_envs, dtype=bool)
    argmax, _ = FrozenTeacher(model, sample=False).predict(obs, None, start)
    sampled, _ = FrozenTeacher(model, sample=True).predict(obs, None, start)
    assert (sampled != argmax).mean() > 0.3


def test_a_frozen_teacher_is_a_frozen_copy() -> None:
    env = venv(agents=4, size=6)
    model = SACHA("AttnPolicy", env, seed=0, policy_kwargs=SMALL)
    teacher = FrozenTeacher(model)
    before = parameters(teacher.policy)
    model.pretrain(60, expert=teacher, settings=DAggerSettings(batch_size=16, learning_rate=1e-2))
    assert all(th.equal(a, b) for a, b in zip(before, teacher.policy.parameters()))
    assert not any(p.requires_grad for p in teacher.policy.parameters())
    with pytest.raises(TypeError, match="FrozenTeacher needs a SACHA model or policy"):
        FrozenTeacher(object())
