"""The curriculum of Section VI-A: promotion rule, pool sampling, limits, the shared-row env and a real short run."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from stable_baselines3.common.logger import configure

from sb3_sacha import SACHA, AgentVecEnv
from sb3_sacha.common.curriculum import Curriculum, CurriculumCallback, CurriculumVecEnv, Task, draw_layout
from sb3_sacha.envs import make_pomapf

SMALL_POLICY = {"features_extractor_kwargs": {"features_dim": 32, "channels": 8, "num_heads": 2}}


def tiny_env(seed: int = 0, **kwargs) -> CurriculumVecEnv:
    settings = {"num_rows": 6, "num_agents": 2, "map_size": 5, "density": 0.0, "max_episode_steps": 8, "epoch_steps": 16}
    return CurriculumVecEnv(**{**settings, **kwargs}, seed=seed)


def test_task_parsing_and_errors() -> None:
    assert Task.parse((2, 10)) == Task.parse({"num_agents": 2, "map_size": 10}) == Task(2, 10)
    assert Task(3, 15).name == "3a_15x15"
    for bad in ((0, 10), (2, 1.5), [2], {"agents": 2, "map_size": 10}, "2x10"):
        with pytest.raises(ValueError, match="task|Task"):
            Task.parse(bad)


def test_promotion_needs_a_full_window_at_the_threshold() -> None:
    curriculum = Curriculum([(2, 10)], threshold=0.9, window=10)
    start = Task(2, 10)
    for success in [True] * 8 + [False]:
        assert curriculum.record(start, success) == []  # window not full yet
    assert curriculum.record(start, True) == [Task(3, 10), Task(2, 15)]  # 9/10 = 0.9: promoted
    assert curriculum.stage == 1 and curriculum.pool == [start, Task(3, 10), Task(2, 15)]
    assert curriculum.record(start, True) == []  # a task promotes once
    below = Curriculum([(2, 10)], threshold=0.9, window=10)
    for success in [True] * 8 + [False] * 2 + [True]:  # the window slides: 0.8, then 0.8 again
        assert below.record(start, success) == []
    assert below.stage == 0 and below.success_rate(start) == pytest.approx(0.8)
    assert below.record(Task(9, 99), True) == []  # episodes of tasks outside the pool are ignored


def test_bad_rules_raise() -> None:
    for kwargs, match in (({"threshold": 1.5}, "threshold"), ({"window": 0}, "window"),
                          ({"agent_step": 0, "size_step": 0}, "never grow"), ({"max_agent_density": 0.0}, "density")):
        with pytest.raises(ValueError, match=match):
            Curriculum(**kwargs)
        with pytest.raises(ValueError, match=match):
            CurriculumCallback(**kwargs)
    with pytest.raises(ValueError, match="exceeds the limits"):
        Curriculum([(80, 10)])


def test_pool_grows_to_the_paper_limits_and_stops() -> None:
    curriculum = Curriculum([(2, 10)], threshold=1.0, window=1)  # the paper's limits: 72 agents, 100 x 100 maps
    while not curriculum.complete:
        for task in list(curriculum.pool):
            curriculum.record(task, True)
    agents = [t.num_agents for t in curriculum.pool]
    sizes = [t.map_size for t in curriculum.pool]
    assert max(agents) == 72 and max(sizes) == 100 and min(sizes) == 10
    assert all(t.num_agents <= 0.2 * t.map_size**2 for t in curriculum.pool)
    assert Task(2, 10) in curriculum.pool and Task(72, 100) in curriculum.pool  # old tasks stay in the pool
    assert curriculum.successors(Task(72, 100)) == []


def test_layouts_fill_the_rows_and_keep_sampling_every_pool_task() -> None:
    pool = [Task(2, 10), Task(3, 10), Task(2, 15), Task(5, 20)]
    rng = np.random.default_rng(0)
    seen: set[Task] = set()
    for _ in range(50):
        layout = draw_layout(pool, 16, rng)
        assert sum(t.num_agents for t in layout) == 16
        seen.update(layout)
    assert seen >= set(pool)  # the early tasks keep being played (plus 1-agent fillers)
    assert draw_layout([Task(3, 10)], 7, rng) == [Task(3, 10), Task(3, 10), Task(1, 10)]  # a filler instance
    with pytest.raises(ValueError, match="more agents than"):
        draw_layout([Task(9, 10)], 8, rng)


def test_state_round_trips_through_pickle_and_state_dict() -> None:
    curriculum = Curriculum([(2, 10)], threshold=0.5, window=2, max_agents=4)
    for success in (True, True, False):
        curriculum.record(Task(2, 10), success)
    copy = pickle.loads(pickle.dumps(curriculum))
    assert copy.state_dict() == curriculum.state_dict() and copy.rules == curriculum.rules and copy.stage == 1
    fresh = Curriculum([(2, 10)], window=2)
    fresh.load_state_dict(curriculum.state_dict())
    assert fresh.pool == curriculum.pool and fresh.promoted == curriculum.promoted
    with pytest.raises(ValueError, match="tasks"):
        fresh.load_state_dict({})


def test_env_keeps_its_rows_and_cuts_episodes_at_the_epoch_end() -> None:
    env = tiny_env(epoch_steps=12)
    space = env.observation_space
    assert env.num_envs == 6 and space["neighbor_agents"].high.max() == 5
    env.set_pool([(2, 5), (3, 5), (4, 6)])
    obs = env.reset()
    counted = 0
    for step in range(1, 25):
        obs, _, dones, infos = env.step(np.random.default_rng(step).integers(0, 5, size=6))
        assert all(space[key].shape == value.shape[1:] for key, value in obs.items())
        for info in infos:
            if "curriculum_task" in info:
                counted += info["curriculum_counted"]
                assert info["curriculum_counted"] is False or "episode_metrics" in info
        if step % 12 == 0:  # every row is done: cut (truncated) or finished naturally
            assert dones.all() and all("terminal_observation" in info for info in infos)
            cut = [info for info in infos if info.get("curriculum_cut")]
            assert all(info["TimeLimit.truncated"] for info in cut)
            assert sum(t.num_agents for t in env.tasks) == 6
        else:
            assert not any(info.get("curriculum_cut") for info in infos)
    assert env.epoch == 3 and counted > 0
    with pytest.raises(ValueError, match="more agents than"):
        env.set_pool([(7, 10)])
    with pytest.raises(ValueError, match="epoch_steps"):
        tiny_env(epoch_steps=8)
    with pytest.raises(ValueError, match="keyword"):
        tiny_env(fov=9)


def test_only_episodes_that_start_early_enough_are_counted() -> None:
    env = tiny_env(epoch_steps=10, max_episode_steps=4)
    env.reset()
    for step in range(1, 11):
        _, _, _, infos = env.step(np.full(6, 4))  # everyone stays: every episode runs to its 4-step limit
        for info in infos:
            if "curriculum_task" in info and not info.get("curriculum_cut"):
                # episodes start at steps 0, 4, 8; the one starting at 8 would end after the cut at 10
                assert info["curriculum_counted"] == (step <= 8)


def test_callback_needs_a_curriculum_env() -> None:
    venv = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=2, map_size=5, density=0.0, max_episode_steps=8)])
    model = SACHA("AttnPolicy", venv, learning_starts=10, batch_size=8, buffer_size=100, policy_kwargs=SMALL_POLICY)
    with pytest.raises(ValueError, match="CurriculumVecEnv"):
        model.learn(4, callback=CurriculumCallback())


def test_real_short_run_promotes_logs_and_resumes_the_stage(tmp_path) -> None:
    model = SACHA("AttnPolicy", tiny_env(), learning_starts=30, batch_size=24, buffer_size=2000, seed=0,
                  policy_kwargs=SMALL_POLICY)
    model.set_logger(configure(str(tmp_path / "log"), ["csv"]))
    callback = CurriculumCallback(threshold=0.0, window=2, max_agents=4, max_map_size=10, max_agent_density=0.5)
    model.learn(300, callback=callback, log_interval=1)
    curriculum = callback.curriculum
    assert curriculum is not None and curriculum.stage >= 1 and model.curriculum is curriculum
    assert set(model.get_env().pool) == set(curriculum.pool) and Task(2, 5) in curriculum.pool
    header = set((tmp_path / "log" / "progress.csv").read_text().splitlines()[0].split(","))
    assert {"curriculum/stage", "curriculum/pool_size", "curriculum/success/2a_5x5"} <= header
    assert "curriculum/pool" not in header  # the pool's text goes to tensorboard only

    model.save(tmp_path / "model.zip")
    state = curriculum.state_dict()
    loaded = SACHA.load(tmp_path / "model.zip", env=tiny_env(seed=1))
    assert loaded.curriculum.state_dict() == state
    resumed = CurriculumCallback(threshold=1.0, window=1000, max_agents=4, max_map_size=10, max_agent_density=0.5)
    loaded.learn(30, callback=resumed, reset_num_timesteps=False)
    assert resumed.curriculum.stage == curriculum.stage and resumed.curriculum.pool == curriculum.pool
    assert set(loaded.get_env().tasks) <= set(curriculum.pool)  # the restored pool was laid out at once
