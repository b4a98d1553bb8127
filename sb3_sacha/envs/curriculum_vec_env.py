"""The curriculum's VecEnv (paper Section VI-A): agent rows shared by instances of tasks drawn from a pool.

It keeps a fixed number of agent rows (so the replay buffer and the policy keep their shapes). An
:class:`~sb3_sacha.envs.AgentVecEnv` fixes its instances' agent counts, so the layout is redrawn every
``epoch_steps`` steps; the episodes still running then are cut as time-limit truncations. The pool comes from a
:class:`~sb3_sacha.common.curriculum.Curriculum`, widened by :class:`~sb3_sacha.common.callbacks.CurriculumCallback`.
"""

from __future__ import annotations

from collections.abc import Iterable
from functools import partial
from typing import Any, cast

import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from sb3_sacha.common.curriculum import Task, TaskLike, check_pool, draw_layout
from sb3_sacha.common.validation import check_positive_int
from sb3_sacha.envs.layout import RowLayout
from sb3_sacha.envs.pomapf import POMAPFEnv
from sb3_sacha.envs.registration import make_random_pomapf
from sb3_sacha.envs.vec_env import AgentVecEnv, row_observation_space


class CurriculumVecEnv(VecEnvWrapper):
    """``num_rows`` agent rows shared by instances of tasks drawn from a pool; a new layout every epoch.

    Each epoch (``epoch_steps`` vector steps, default 4 x ``max_episode_steps``) splits the rows into instances
    of pool tasks (:func:`~sb3_sacha.common.curriculum.draw_layout`) and plays them in an
    :class:`~sb3_sacha.envs.AgentVecEnv`; every reset of an instance draws a new random map and instance of its task.
    At the end of an epoch the episodes still running are cut: their rows are done with ``TimeLimit.truncated`` (and
    ``curriculum_cut``), so SB3 and SACHA bootstrap them like time limits, and the next observation comes from the
    new layout.

    Rows of a finished instance carry ``curriculum_task`` (a :class:`Task`) and ``curriculum_counted``: whether
    the episode started at least ``max_episode_steps`` before the epoch's end — such episodes always finish
    before the cut, so counting only them keeps the success statistics free of the cut's bias towards short
    (successful) episodes.

    The observation space is the AgentVecEnv's for ``num_rows`` agents, whatever the layout.

    :param num_rows: number of agent rows (the VecEnv's ``num_envs``); bounds the agents of any task.
    :param num_agents: agents of the initial task (paper: 2).
    :param map_size: map side of the initial task (paper: 10).
    :param density: obstacle density; ``None`` draws it from the training distribution at every reset.
    :param epoch_steps: vector steps between layouts (must exceed ``max_episode_steps``).
    :param tasks: the initial pool instead of ``(num_agents, map_size)``.
    :param seed: seed of the layouts and instances.
    :param env_kwargs: :class:`~sb3_sacha.envs.POMAPFEnv` keywords (``max_episode_steps``, ``fov_size``, ...).
    """

    def __init__(self, num_rows: int = 64, num_agents: int = 2, map_size: int = 10, density: float | None = None,
                 epoch_steps: int | None = None, tasks: Iterable[TaskLike] | None = None, seed: int | None = None,
                 **env_kwargs: Any) -> None:
        self.num_rows, self.density, self.env_kwargs = check_positive_int("num_rows", num_rows), density, dict(env_kwargs)
        self._rng = np.random.default_rng(seed)
        self._pool: list[Task] = []
        self._relayout = False
        self.set_pool([Task(num_agents, map_size)] if tasks is None else [Task.parse(t) for t in tasks])
        venv = self._build(draw_layout(self._pool, self.num_rows, self._rng))
        probe = cast(POMAPFEnv, venv.envs[0])
        self.max_episode_steps = int(probe.max_episode_steps)
        self.epoch_steps = 4 * self.max_episode_steps if epoch_steps is None else int(epoch_steps)
        if self.epoch_steps <= self.max_episode_steps:
            raise ValueError(f"epoch_steps ({self.epoch_steps}) must exceed max_episode_steps ({self.max_episode_steps})")
        space = row_observation_space(probe.num_neighbors, probe.fov_size, self.num_rows, self.num_rows)
        super().__init__(venv, observation_space=space, action_space=venv.action_space)
        self.venv: AgentVecEnv
        self.epoch, self._epoch_step, self._relayout = 0, 0, False
        self._episode_start = np.zeros(venv.num_instances, dtype=np.int64)

    # ------------------------------------------------------------------ pool and layout
    @property
    def pool(self) -> tuple[Task, ...]:
        return tuple(self._pool)

    @property
    def layout(self) -> RowLayout:
        """The row layout of the current epoch (one instance per entry of :attr:`tasks`)."""
        return self.venv.layout

    def set_pool(self, tasks: Iterable[TaskLike], relayout: bool = False) -> None:
        """Draw the next layouts from ``tasks``; ``relayout=True`` cuts the current epoch at the next step."""
        pool = list(dict.fromkeys(Task.parse(t) for t in tasks))
        check_pool(pool, self.num_rows)
        self._pool = pool
        self._relayout = self._relayout or relayout

    def _build(self, layout: list[Task]) -> AgentVecEnv:
        fns = [partial(make_random_pomapf, t.num_agents, t.map_size, self.density, **self.env_kwargs) for t in layout]
        try:
            venv = AgentVecEnv(fns)
        except TypeError as error:
            raise ValueError(f"bad environment keyword in {sorted(self.env_kwargs)}: {error}") from error
        self.tasks = layout
        return venv

    def _start_epoch(self) -> VecEnvObs:
        self.venv.close()
        self.venv = self._build(draw_layout(self._pool, self.num_rows, self._rng))
        self.venv.seed(int(self._rng.integers(2**31 - 1)))
        self.epoch, self._epoch_step, self._relayout = self.epoch + 1, 0, False
        self._episode_start = np.zeros(len(self.tasks), dtype=np.int64)
        return self.venv.reset()

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> VecEnvObs:
        """Start a new epoch: a fresh layout drawn from the pool."""
        return self._start_epoch()

    def seed(self, seed: int | None = None) -> list[int | None]:
        self._rng = np.random.default_rng(seed)
        return [None if seed is None else seed + row for row in range(self.num_envs)]

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        self._epoch_step += 1
        if dones.any():
            self._annotate(dones, infos)
        if self._epoch_step >= self.epoch_steps or self._relayout:
            obs = self._cut(obs, dones, infos)
        return obs, rewards, dones, infos

    def _annotate(self, dones: np.ndarray, infos: list[dict[str, Any]]) -> None:
        layout = self.layout
        for b in np.unique(layout.row_instance[dones]):
            task = self.tasks[b]
            counted = bool(self._episode_start[b] + self.max_episode_steps <= self.epoch_steps)
            for info in infos[layout.slice(b)]:
                info["curriculum_task"] = task
                info["curriculum_counted"] = counted
            self._episode_start[b] = self._epoch_step

    def _cut(self, obs: Any, dones: np.ndarray, infos: list[dict[str, Any]]) -> VecEnvObs:
        for row in np.flatnonzero(~dones):
            info = infos[row]
            info["terminal_observation"] = {key: value[row].copy() for key, value in obs.items()}
            info["TimeLimit.truncated"] = True
            info["curriculum_cut"] = True
        dones[:] = True
        return self._start_epoch()


__all__ = ["CurriculumVecEnv"]
