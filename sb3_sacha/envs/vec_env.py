"""``AgentVecEnv``: an SB3 ``VecEnv`` over multi-agent MAPF environments in which every agent is one batch row."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from typing import Any, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import OrderEnforcing, PassiveEnvChecker, TimeLimit
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn, tile_images

from sb3_sacha.envs.config import N_ACTIONS
from sb3_sacha.envs.episodes import BatchedEpisodes
from sb3_sacha.envs.layout import RowLayout
from sb3_sacha.envs.pomapf import POMAPFEnv, agent_observation_space
from sb3_sacha.envs.rendering import render_ansi, render_rgb
from sb3_sacha.envs.view import InstanceView, batch_views

#: upper bound of the integer cell coordinates in the observation and state spaces
INT_HIGH = np.iinfo(np.int32).max


def row_observation_space(num_neighbors: int, fov_size: int, num_rows: int, max_agents: int) -> spaces.Dict:
    """Per-row space: the agent's observation plus the row index of each slot, its instance's first row, its cell."""
    per_agent = agent_observation_space(num_neighbors, fov_size, max_agents)
    per_agent["neighbor_rows"] = spaces.Box(-1, num_rows - 1, shape=(num_neighbors,), dtype=np.int64)
    per_agent["instance_start"] = spaces.Box(0, num_rows - 1, shape=(1,), dtype=np.int64)
    per_agent["position"] = spaces.Box(0, INT_HIGH, shape=(2,), dtype=np.int64)
    return spaces.Dict(per_agent)


#: wrappers ``gymnasium.make`` adds that change nothing AgentVecEnv needs; a TimeLimit's step limit is taken over
TRANSPARENT_WRAPPERS: tuple[type[gym.Wrapper], ...] = (TimeLimit, OrderEnforcing, PassiveEnvChecker)


def unwrap_pomapf(env: Any, index: int = 0) -> POMAPFEnv:
    """The :class:`POMAPFEnv` inside ``env`` (itself, or what ``gymnasium.make("POMAPF-v0", ...)`` returns).

    The wrappers ``gymnasium.make`` adds (:data:`TRANSPARENT_WRAPPERS`) are peeled off. A ``TimeLimit``'s
    ``max_episode_steps`` becomes the environment's own step limit (the smallest, if several), whatever the
    environment's own was, so the episode truncates where the wrapper would have truncated it and the episode
    metrics know the limit. Any other wrapper is a TypeError naming it: AgentVecEnv steps the POMAPFEnv directly,
    so a wrapper's changes to observations, actions or rewards would be silently skipped.
    """
    limits: list[int] = []
    layer = env
    while isinstance(layer, gym.Wrapper):
        if not isinstance(layer, TRANSPARENT_WRAPPERS):
            allowed = ", ".join(wrapper.__name__ for wrapper in TRANSPARENT_WRAPPERS)
            raise TypeError(
                f"environment {index} is wrapped in {type(layer).__name__}, which AgentVecEnv cannot honour: it steps the "
                f"POMAPFEnv inside directly, so the wrapper would be bypassed. Only {allowed} (what gymnasium.make adds) "
                "may wrap it; wrap the AgentVecEnv in a VecEnvWrapper instead"
            )
        if isinstance(layer, TimeLimit):
            limits.append(int(layer._max_episode_steps))
        layer = layer.env
    if not isinstance(layer, POMAPFEnv):
        raise TypeError(f"environment {index} is a {type(layer).__name__}, AgentVecEnv needs POMAPFEnv instances "
                        "(or gymnasium.make of a POMAPF id)")
    if limits and min(limits) != layer.max_episode_steps:
        layer.rules = dataclasses.replace(layer.rules, max_episode_steps=min(limits))
        layer.max_episode_steps = layer.rules.max_episode_steps
    return layer


def pad_images(images: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Pad RGB images of different sizes with white to a common size (for tiling)."""
    height = max(image.shape[0] for image in images)
    width = max(image.shape[1] for image in images)
    padded = []
    for image in images:
        canvas = np.full((height, width, 3), 255, dtype=np.uint8)
        canvas[: image.shape[0], : image.shape[1]] = image
        padded.append(canvas)
    return padded


class AgentVecEnv(VecEnv):
    """Vectorised MAPF where each agent of each instance is one row (``num_envs`` = total number of agents).

    Rows are laid out instance after instance (:attr:`layout`, a :class:`~sb3_sacha.envs.layout.RowLayout`). All
    :class:`POMAPFEnv` instances are stepped together in one vectorised call of a shared engine (maps of different
    sizes included); the sub-environments then only draw new instances and hold settings. When an instance ends,
    all its rows are done, it resets automatically, ``infos[row]["terminal_observation"]`` holds the row's last
    observation, ``"TimeLimit.truncated"`` marks a truncation, ``"episode"`` (``r``, ``l``, ``t``) plus
    ``"episode_metrics"`` (success, completion times, average step per agent, collisions) describe the finished
    episode, and ``"instance"`` (its index) with ``"row_layout"`` (:attr:`layout`) say which rows it had.
    :meth:`instance_views` gives the live state of every instance (map, goals, distance maps, positions) to
    privileged readers: baselines, the shield, rendering.

    Besides the agent's own observation (``fov``, ``neighbor_agents``, ``slot_mask``) every row carries
    ``neighbor_rows`` (row of each slot, -1 if empty), ``instance_start`` (first row of its instance) and ``position``.

    :param env_fns: callables that each build one :class:`POMAPFEnv`, or what ``gymnasium.make`` returns for a
        POMAPF id: its ``TimeLimit`` sets the step limit (:func:`unwrap_pomapf`); other wrappers are refused. Each
        callable must build its own environment object.
    """

    def __init__(self, env_fns: Sequence[Callable[[], gym.Env]]) -> None:
        if not env_fns:
            raise ValueError("AgentVecEnv needs at least one environment")
        self._given_envs = [fn() for fn in env_fns]
        self.envs = [unwrap_pomapf(env, k) for k, env in enumerate(self._given_envs)]
        first = self.envs[0]
        owner: dict[int, int] = {}
        for k, env in enumerate(self.envs):
            if owner.setdefault(id(env), k) != k:
                raise ValueError(
                    f"environments {owner[id(env)]} and {k} are the same {type(env).__name__} object; every instance needs "
                    "its own: build a new one in each callable, e.g. [lambda: gym.make('POMAPF-v0', ...) for _ in range(n)]"
                )
            if env.render_mode != first.render_mode:
                raise ValueError(f"environment {k} has render_mode={env.render_mode!r}, environment 0 {first.render_mode!r}")
            settings = (env.fov_size, env.num_neighbors, env.heuristic_norm, env.vertex_conflicts)
            expected = (first.fov_size, first.num_neighbors, first.heuristic_norm, first.vertex_conflicts)
            if settings != expected:
                raise ValueError(f"environment {k} has (fov_size, num_neighbors, heuristic_norm, vertex_conflicts)="
                                 f"{settings}, environment 0 has {expected}")
        #: which rows belong to which environment (instance): fixed for the VecEnv's life
        self.layout = RowLayout([env.num_agents for env in self.envs])
        self._batch = BatchedEpisodes(first.fov_size, first.num_neighbors, first.heuristic_norm, first.vertex_conflicts)
        for k, env in enumerate(self.envs):
            env.attach(self._batch, k)
        layout = self.layout
        observation_space = row_observation_space(first.num_neighbors, first.fov_size, layout.num_rows,
                                                  int(layout.counts.max()))
        super().__init__(layout.num_rows, observation_space, spaces.Discrete(N_ACTIONS))
        self._actions: np.ndarray | None = None
        self._episode_start = np.zeros(len(self.envs))
        self._started = False

    # ------------------------------------------------------------------ layout and instance state
    @property
    def num_instances(self) -> int:
        return self.layout.num_instances

    # the layout's arrays under the VecEnv's public names
    @property
    def agent_counts(self) -> np.ndarray:
        """(instances,) agents of each environment: ``layout.counts``."""
        return self.layout.counts

    @property
    def env_row_starts(self) -> np.ndarray:
        """(instances,) first row of each environment: ``layout.starts``."""
        return self.layout.starts

    @property
    def agent_instance(self) -> np.ndarray:
        """(num_envs,) instance (environment) index of every row: ``layout.row_instance``."""
        return self.layout.row_instance

    def instance_views(self) -> list[InstanceView]:
        """The live state of every instance (map, goals, distance maps, positions, step, rows), in instance order."""
        return batch_views(self._batch)

    # ------------------------------------------------------------------ helpers

    def _observe(self, rows: np.ndarray | None = None) -> dict[str, np.ndarray]:
        world = self._batch.world
        fov, neighbor_rows = world.observe(rows)
        instance_start = self.layout.first_row_of_rows.copy() if rows is None else self.layout.first_row_of_rows[rows]
        empty = neighbor_rows < 0
        return {
            "fov": fov,
            "neighbor_agents": np.where(empty, -1, neighbor_rows - instance_start[:, None]),
            "slot_mask": (~empty).astype(np.float32),
            "neighbor_rows": neighbor_rows,
            "instance_start": instance_start[:, None],
            "position": world.positions(rows),
        }

    def _new_instances(self, indices: np.ndarray, explicit_reset: bool = False) -> list:
        """Next instances of environments ``indices``; seeds and options set for the next reset apply to ``reset()`` only."""
        instances = []
        for k in indices:
            first_row = int(self.layout.starts[k])
            seed, options = (self._seeds[first_row], self._options[first_row] or None) if explicit_reset else (None, None)
            instances.append(self.envs[k].sample_episode(options, seed=seed))
        return instances

    def _check_layout(self) -> None:
        if self._batch.world.layout != self.layout:
            raise RuntimeError(f"the environments' agent counts changed from {self.layout.counts.tolist()} to "
                               f"{self._batch.world.layout.counts.tolist()}: an AgentVecEnv's rows are fixed")

    # ------------------------------------------------------------------ VecEnv API
    def seed_rows(self, seeds: Sequence[int | None]) -> None:
        """Seeds of the next ``reset()``, one per row, as :meth:`seed` sets them (an instance uses its first row's).

        :param seeds: one seed (or None: no reseeding) per row.
        """
        if len(seeds) != self.num_envs:
            raise ValueError(f"a list of seeds needs one seed per row ({self.num_envs}), got {len(seeds)}")
        self._seeds = list(seeds)

    def reset(self) -> VecEnvObs:
        indices = np.arange(len(self.envs))
        self._batch.set_instances(self._new_instances(indices, explicit_reset=True), [env.rules for env in self.envs])
        self._check_layout()
        self._reset_seeds()
        self._reset_options()
        self._episode_start[:] = time.perf_counter()
        self._started = True
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return self._observe()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        actions = np.asarray(self._actions).reshape(-1)
        if actions.shape != (self.num_envs,):
            raise ValueError(f"AgentVecEnv expects one action per row ({self.num_envs}), "
                             f"got shape {np.shape(cast(np.ndarray, self._actions))}")
        batch = self._batch
        rewards, terminated, truncated, _ = batch.step(actions)
        finished = terminated | truncated
        obs = self._observe()
        dones = finished[self.layout.row_instance]
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if finished.any():
            self._finish_episodes(np.flatnonzero(finished), terminated, truncated, obs, infos)
        return obs, rewards, dones, infos

    def _finish_episodes(self, indices: np.ndarray, terminated: np.ndarray, truncated: np.ndarray,
                         obs: dict[str, np.ndarray], infos: list[dict[str, Any]]) -> None:
        batch, now = self._batch, time.perf_counter()
        rows = self.layout.rows_of(indices)
        terminal = {key: value[rows] for key, value in obs.items()}  # fancy indexing copies
        position = 0
        for b in indices:
            metrics = batch.metrics(int(b))
            episode_length, elapsed = metrics["steps"], round(now - float(self._episode_start[b]), 6)
            time_limit = bool(truncated[b] and not terminated[b])
            for k in range(metrics["num_agents"]):
                row = int(rows[position])
                info = infos[row]
                info["terminal_observation"] = {key: value[position] for key, value in terminal.items()}
                info["TimeLimit.truncated"] = time_limit
                info["episode"] = {"r": float(metrics["returns"][k]), "l": episode_length, "t": elapsed}
                info["episode_metrics"] = metrics
                info["completion_time"] = int(metrics["completion_times"][k])
                info["is_success"] = metrics["success"]  # SB3 logs rollout/success_rate from it
                info["instance"], info["row_layout"] = int(b), self.layout
                position += 1
        batch.replace_instances(cast("Sequence[int]", indices), self._new_instances(indices),
                                [self.envs[b].rules for b in indices])
        self._check_layout()
        self._episode_start[indices] = now
        for key, value in self._observe(rows).items():
            obs[key][rows] = value

    def close(self) -> None:
        for env in self.envs:
            env.close()

    # ------------------------------------------------------------------ attributes (rows map to their environment)
    def _row_envs(self, indices: VecEnvIndices) -> list[gym.Env]:
        return [self.envs[self.layout.row_instance[i]] for i in self._get_indices(indices)]

    def _distinct_envs(self, indices: VecEnvIndices) -> list[gym.Env]:
        seen: dict[int, gym.Env] = {}
        for env in self._row_envs(indices):
            seen.setdefault(id(env), env)
        return list(seen.values())

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(env, attr_name) for env in self._row_envs(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for env in self._distinct_envs(indices):
            setattr(env, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        """Call a method once per distinct environment among ``indices``; each row gets its environment's result."""
        results = {id(env): getattr(env, method_name)(*method_args, **method_kwargs) for env in self._distinct_envs(indices)}
        return [results[id(env)] for env in self._row_envs(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """Whether each row's environment, as its callable built it (wrappers included), is wrapped in ``wrapper_class``."""
        from stable_baselines3.common import env_util

        given = [self._given_envs[self.layout.row_instance[i]] for i in self._get_indices(indices)]
        return [env_util.is_wrapped(env, wrapper_class) for env in given]

    # ------------------------------------------------------------------ rendering
    def get_images(self) -> Sequence[np.ndarray]:
        """One RGB image per instance (not per row)."""
        return [render_rgb(view.grid, view.positions, view.goals) for view in self.instance_views()]

    def render(self, mode: str | None = None) -> np.ndarray | str | None:  # type: ignore[override]  # "ansi": a str
        mode = mode or self.render_mode
        if mode == "ansi":
            return "\n\n".join(render_ansi(view.grid, view.positions, view.goals) for view in self.instance_views())
        if mode == "rgb_array" and self.render_mode == "rgb_array":
            return tile_images(pad_images(self.get_images()))
        return super().render(mode)

    # ------------------------------------------------------------------ live state
    @property
    def positions(self) -> np.ndarray:
        """(num_envs, 2) current cell of every row."""
        return self._batch.world.positions()

    @property
    def on_goal(self) -> np.ndarray:
        return self._batch.world.on_goal()

    @property
    def collisions(self) -> np.ndarray:
        """(num_envs,) whether each row's last move collided."""
        return self._batch.last_collided.copy()
