"""The per-instance expert of the planner warm start (``PerInstanceExpert``, beyond the paper): each instance of the
environment is labelled by its own expert, e.g. a shielded teacher on room maps and PIBT + swap on the warehouse."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sb3_sacha import SACHA, AgentVecEnv
from sb3_sacha.baselines import make_baseline
from sb3_sacha.envs import make_pomapf
from sb3_sacha.sacha.imitation import DAggerSettings, PerInstanceExpert, ShieldedTeacher

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import warm_start  # noqa: E402

SMALL = {"features_extractor_kwargs": {"features_dim": 32, "channels": 8, "num_heads": 2}}


def venv(counts: tuple[int, ...] = (3, 5, 4), size: int = 6, steps: int = 8) -> AgentVecEnv:
    env = AgentVecEnv([lambda n=n: make_pomapf("POMAPF-v0", num_agents=n, map_size=size, density=0.1,
                                               max_episode_steps=steps) for n in counts])
    env.seed(0)
    return env


class Constant:
    """An expert that always answers ``action``, counts its calls and returns as its state the calls so far."""

    def __init__(self, action: int) -> None:
        self.action, self.calls, self.given = action, 0, []

    def predict(self, observation: Any, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        self.calls += 1
        self.given.append(state)
        return np.full(len(episode_start), self.action, dtype=np.int64), self.calls


def test_each_row_takes_its_instances_expert_and_every_expert_is_asked_every_step() -> None:
    env = venv()
    experts = [Constant(1), Constant(3), Constant(4)]
    mixed = PerInstanceExpert(env, experts, [2, 0, 2])
    env.reset()
    episode_start = np.ones(env.num_envs, dtype=bool)
    for _ in range(3):
        labels, state = mixed.predict(None, None, episode_start)
        assert state is None
        np.testing.assert_array_equal(labels, np.array([4, 1, 4])[env.agent_instance])
    assert [e.calls for e in experts] == [3, 3, 3]  # the unused expert too
    assert all(e.given == [None, 1, 2] for e in experts)  # each given back the state it returned


def test_a_planner_and_a_shielded_teacher_side_by_side_label_as_each_alone() -> None:
    env = venv(steps=5)
    model = SACHA("AttnPolicy", env, seed=0, policy_kwargs=SMALL)
    mixed = PerInstanceExpert(env, [ShieldedTeacher(model, env, seed=2), make_baseline("pibt_swap", env, seed=5)], [1, 0, 1])
    alone_teacher, alone_planner = ShieldedTeacher(model, env, seed=2), make_baseline("pibt_swap", env, seed=5)
    obs = env.reset()
    episode_start = np.ones(env.num_envs, dtype=bool)
    teacher_rows = env.agent_instance == 1
    rng = np.random.default_rng(0)
    for _ in range(8):  # past the first episodes' ends, where the teacher's memory restarts
        labels, _ = mixed.predict(obs, None, episode_start)
        from_teacher, _ = alone_teacher.predict(obs, None, episode_start)
        from_planner, _ = alone_planner.predict(obs, None, episode_start)
        np.testing.assert_array_equal(labels[teacher_rows], from_teacher[teacher_rows])
        np.testing.assert_array_equal(labels[~teacher_rows], from_planner[~teacher_rows])
        np.testing.assert_allclose(mixed.experts[0].state, alone_teacher.state)  # its memory covers every row
        obs, _, dones, _ = env.step(rng.integers(0, 5, env.num_envs))
        episode_start = dones.astype(bool)


def test_the_warm_start_runs_with_a_per_instance_expert() -> None:
    env = venv()
    model = SACHA("AttnPolicy", env, seed=0, policy_kwargs=SMALL)
    expert = PerInstanceExpert(env, [ShieldedTeacher(model, env, seed=0), make_baseline("pibt", env, seed=0)], [0, 1, 1])
    model.pretrain(60, expert=expert, settings=DAggerSettings(batch_size=12))
    assert model.pretrain_timesteps >= 60


def test_bad_per_instance_experts_are_refused() -> None:
    env = venv()
    with pytest.raises(ValueError, match="at least one expert"):
        PerInstanceExpert(env, [], [])
    with pytest.raises(TypeError, match=r"experts\[1\] has no predict"):
        PerInstanceExpert(env, [Constant(0), object()], [0, 0, 0])  # type: ignore[list-item]
    with pytest.raises(ValueError, match="one integer per instance of the env \\(3\\)"):
        PerInstanceExpert(env, [Constant(0)], [0, 0])
    with pytest.raises(ValueError, match="one integer per instance"):
        PerInstanceExpert(env, [Constant(0)], [0.0, 0.0, 0.0])  # type: ignore[list-item]
    with pytest.raises(ValueError, match="index the 2 experts"):
        PerInstanceExpert(env, [Constant(0), Constant(1)], [0, 2, 1])


def test_teacher_on_rooms_gives_the_generated_room_maps_to_the_teacher(monkeypatch: pytest.MonkeyPatch) -> None:
    rooms = warm_start.RoomMapSampler((16, 16))
    monkeypatch.setitem(warm_start.POOLS, "test_rooms", [(rooms, None, 2, 8), (8, 0.1, 2, 8), (rooms, None, 2, 8)])
    monkeypatch.setitem(warm_start.POOLS, "test_plain", [(8, 0.1, 2, 8)])
    teacher, planner = Constant(0), Constant(1)
    expert = warm_start.teacher_on_rooms(warm_start.make_env(0, pool="test_rooms"), "test_rooms", teacher, planner)
    assert expert.instance_expert.tolist() == [0, 1, 0]
    assert expert.experts == [teacher, planner]
    with pytest.raises(ValueError, match="'test_plain' has no generated room maps"):
        warm_start.teacher_on_rooms(warm_start.make_env(0, pool="test_plain"), "test_plain", teacher, planner)
