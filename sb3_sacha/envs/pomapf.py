"""The partially observable MAPF environment: a multi-agent ``gymnasium.Env`` (Sections II and IV of the paper)."""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_sacha.common.validation import check_int_at_least
from sb3_sacha.envs.config import DEFAULT_VERTEX_CONFLICTS, N_ACTIONS, RewardConfig
from sb3_sacha.envs.engine import Instance, make_instance
from sb3_sacha.envs.episodes import BatchedEpisodes, EpisodeRules
from sb3_sacha.envs.instances import sample_instance
from sb3_sacha.envs.layout import RowLayout
from sb3_sacha.envs.maps import load_map
from sb3_sacha.envs.rendering import render_ansi, render_rgb
from sb3_sacha.envs.samplers import MapSource
from sb3_sacha.envs.view import InstanceView, batch_views

#: the keys of ``reset(options=...)``
RESET_OPTIONS = frozenset({"grid", "starts", "goals"})
_MAX_MAP_DRAWS = 100
#: draws (n, 2) starts and goals of n agents on a grid from an RNG, like :func:`~sb3_sacha.envs.instances.sample_instance`
InstanceSampler = Callable[[np.ndarray, int, np.random.Generator], tuple[np.ndarray, np.ndarray]]


def agent_observation_space(num_neighbors: int, fov_size: int, max_agents: int) -> dict[str, spaces.Space]:
    """Spaces of one agent's observation: its K field-of-view slots, their agent indices and the slot mask."""
    shape = (num_neighbors, 3, fov_size, fov_size)
    return {
        "fov": spaces.Box(-1.0, 1.0, shape=shape, dtype=np.float32),
        "neighbor_agents": spaces.Box(-1, max(max_agents - 1, 0), shape=(num_neighbors,), dtype=np.int64),
        "slot_mask": spaces.Box(0.0, 1.0, shape=(num_neighbors,), dtype=np.float32),
    }


def _check_int(name: str, value: Any, low: int) -> int:
    """``value`` as an int, or ValueError unless it is an integer (not a float, not a bool) >= ``low``."""
    return check_int_at_least(f"POMAPFEnv: {name}", value, low)


def _check_unit(name: str, value: Any) -> float:
    """``value`` as a float, or ValueError unless it is a finite number in [0, 1]."""
    if (isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value)
            or not 0 <= cast(float, value) <= 1):
        raise ValueError(f"POMAPFEnv: {name} must be a number in [0, 1], got {value!r}")
    return float(value)


class POMAPFEnv(gym.Env):
    """Partially observable MAPF on a 4-connected grid; every agent sees an ``L x L`` window around itself.

    ``step`` takes one action per agent (0 up, 1 down, 2 left, 3 right, 4 stay) and returns per-agent rewards.
    Observations carry a leading agent axis: ``fov`` (n, K, 3, L, L) float32 with channels obstacles, agents and the
    slot agent's heuristic map; ``neighbor_agents`` (n, K) the agent index of each slot (-1 = empty); ``slot_mask`` (n, K).

    :param grid: a boolean grid (True = obstacle), a MovingAI map path or name, or a callable drawing a grid from
        the environment's RNG at every reset (e.g. :class:`~sb3_sacha.envs.samplers.RandomGridSampler`).
    :param starts: (n, 2) start cells (row, col); with ``goals`` it fixes the instance, otherwise ``num_agents``
        starts and goals are sampled at every reset.
    :param goals: (n, 2) goal cells.
    :param num_agents: number of agents to sample when no instance is given.
    :param instance_sampler: how the starts and goals are drawn at every reset when no instance is given:
        ``sampler(grid, num_agents, rng) -> (starts, goals)``; None: uniformly (:func:`sample_instance`, the paper's).
        Beyond the paper, :class:`~sb3_sacha.envs.jams.PlantedSwaps` plants head-on encounters in narrow passages.
    :param fov_size: side ``L`` of the field of view (paper: 9).
    :param num_neighbors: ``K``, the number of slots including the agent itself (paper: 3).
    :param max_episode_steps: step limit; the episode truncates there.
    :param hurl_lambda: lambda of HuRL reward shaping (Eq. 1); 1 turns shaping off.
    :param gamma: the discount used in the shaping term.
    :param heuristic_norm: ``"relative"`` (default, map-size invariant), ``"global"`` (distance / max distance) or
        ``"relative_distance"`` (relative, each slot agent's own cell holding its squashed remaining distance) or
        ``"relative_distance_priority"`` (beyond the paper: ``"relative_distance"`` whose agents channel marks the
        visible agents that PIBT's priority rule ranks below the observer; docs/environment.md).
    :param vertex_conflicts: when several agents move into the same free cell, ``"lowest_index"`` (default, the
        authors' environment) lets the lowest-index one in and the others stay; ``"cancel_all"`` makes all stay.
    :param rewards: a :class:`RewardConfig` or a dict overriding some of its constants.
    :param seed: seed of the first reset when ``reset`` gets none.
    :param render_mode: ``"ansi"`` or ``"rgb_array"``.
    """

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}

    def __init__(
        self,
        grid: MapSource | str | Path,
        starts: np.ndarray | None = None,
        goals: np.ndarray | None = None,
        num_agents: int | None = None,
        *,
        instance_sampler: InstanceSampler | None = None,
        fov_size: int = 9,
        num_neighbors: int = 3,
        max_episode_steps: int = 256,
        hurl_lambda: float = 0.1,
        gamma: float = 0.99,
        heuristic_norm: str = "relative",
        vertex_conflicts: str = DEFAULT_VERTEX_CONFLICTS,
        rewards: RewardConfig | dict[str, float] | None = None,
        seed: int | None = None,
        render_mode: str | None = None,
    ) -> None:
        super().__init__()
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        if isinstance(grid, (str, Path)):
            grid = load_map(grid)
        self._map_source: MapSource = grid if callable(grid) else np.ascontiguousarray(grid, dtype=bool)
        if not callable(self._map_source) and self._map_source.ndim != 2:
            raise ValueError(f"grid must be 2-D (rows, cols), got shape {self._map_source.shape}")
        self._fixed_instance: Instance | None = None
        if (starts is None) != (goals is None):
            raise ValueError("give both starts and goals, or neither")
        if starts is not None:
            if callable(self._map_source):
                raise ValueError("a fixed instance (starts, goals) needs a fixed grid, not a map sampler")
            self._fixed_instance = make_instance(self._map_source, starts, cast(np.ndarray, goals))
            n = self._fixed_instance.num_agents
            if num_agents is not None and num_agents != n:
                raise ValueError(f"num_agents={num_agents} does not match the {n} given starts")
            num_agents = n
            if instance_sampler is not None:
                raise ValueError("POMAPFEnv: instance_sampler draws starts and goals: give it or a fixed instance "
                                 "(starts, goals)")
        if instance_sampler is not None and not callable(instance_sampler):
            raise ValueError(f"POMAPFEnv: instance_sampler must be callable (grid, num_agents, rng) -> (starts, goals), "
                             f"got {instance_sampler!r}")
        self.instance_sampler = instance_sampler
        if num_agents is None:
            raise ValueError("num_agents must be a positive integer when no instance is given, got None")
        self.num_agents = _check_int("num_agents", num_agents, 1)
        if self._fixed_instance is None and not callable(self._map_source):
            free = int((~self._map_source).sum())
            if free < self.num_agents:
                raise ValueError(f"POMAPFEnv: num_agents={self.num_agents} exceeds the {free} free cells of the grid")
        self._layout = RowLayout([self.num_agents])
        self.fov_size = _check_int("fov_size", fov_size, 3)
        self.num_neighbors = _check_int("num_neighbors", num_neighbors, 1)
        self.heuristic_norm = heuristic_norm
        self.vertex_conflicts = vertex_conflicts
        self.render_mode = render_mode
        self.rules = EpisodeRules(RewardConfig.from_value(rewards), _check_unit("hurl_lambda", hurl_lambda),
                                  _check_unit("gamma", gamma), _check_int("max_episode_steps", max_episode_steps, 1))
        self.max_episode_steps = self.rules.max_episode_steps
        self._batch = BatchedEpisodes(self.fov_size, self.num_neighbors, heuristic_norm, vertex_conflicts)  # odd L, rules
        self._index = 0  # of this environment's instance in ``_batch``
        self._attached = False
        self._initial_seed = None if seed is None else _check_int("seed", seed, 0)
        self._needs_reset = True
        n = self.num_agents
        per_agent = cast("dict[str, spaces.Box]", agent_observation_space(self.num_neighbors, self.fov_size, n))
        self.observation_space = spaces.Dict(
            {
                key: spaces.Box(space.low.min(), space.high.max(), shape=(n, *space.shape), dtype=space.dtype)
                for key, space in per_agent.items()
            }
        )
        self.action_space = spaces.MultiDiscrete(np.full(n, N_ACTIONS))

    # ------------------------------------------------------------------ instances
    def sample_episode(self, options: dict[str, Any] | None = None, seed: int | None = None) -> Instance:
        """Draw the next episode's instance from this environment's RNG (a fixed instance is returned as is).

        :param options: reset options (:data:`RESET_OPTIONS`): a grid, or a whole instance (``starts``, ``goals``).
        :param seed: reseed the RNG first, as ``reset(seed=...)`` does (the constructor's ``seed`` is used once when
            no seed is given).
        """
        seed = self._take_seed(seed)
        if seed is not None:
            self._np_random, self._np_random_seed = gym.utils.seeding.np_random(seed)
        options = dict(options or {})
        unknown = sorted(set(options) - RESET_OPTIONS)
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; known: {sorted(RESET_OPTIONS)}")
        if "starts" in options or "goals" in options:
            grid = options.get("grid", self._map_source if not callable(self._map_source) else None)
            if grid is None or "starts" not in options or "goals" not in options:
                raise ValueError("reset options need 'starts' and 'goals' (and 'grid' when the map is sampled)")
            instance = make_instance(np.asarray(grid, dtype=bool), options["starts"], options["goals"])
            if instance.num_agents != self.num_agents:
                raise ValueError(f"reset options give {instance.num_agents} agents, the environment has {self.num_agents}")
            return instance
        if self._fixed_instance is not None:
            return self._fixed_instance
        rng = self.np_random
        grid = options.get("grid")
        for _ in range(_MAX_MAP_DRAWS):
            candidate = np.asarray(grid, dtype=bool) if grid is not None else self._draw_grid(rng)
            if (~candidate).sum() >= self.num_agents:
                if self.instance_sampler is None:
                    starts, goals = sample_instance(candidate, self.num_agents, rng)
                    return make_instance(candidate, starts, goals, validate=False)
                starts, goals = self.instance_sampler(candidate, self.num_agents, rng)
                if len(starts) != self.num_agents:
                    raise ValueError(f"instance_sampler {self.instance_sampler!r} drew {len(starts)} starts for "
                                     f"{self.num_agents} agents")
                return make_instance(candidate, starts, goals)  # validated: the sampler is the user's
            if grid is not None or not callable(self._map_source):
                break
        raise ValueError(f"the map has fewer free cells than the {self.num_agents} agents requested")

    def _take_seed(self, seed: int | None) -> int | None:
        """``seed``, or the constructor's seed the first time none is given."""
        if seed is None and self._initial_seed is not None:
            seed, self._initial_seed = self._initial_seed, None
        return seed

    def _draw_grid(self, rng: np.random.Generator) -> np.ndarray:
        source = self._map_source
        return np.ascontiguousarray(source(rng) if callable(source) else source, dtype=bool)

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict[str, np.ndarray], dict]:
        if self._attached:
            raise RuntimeError("this environment is driven by an AgentVecEnv; reset the vector environment instead")
        super().reset(seed=self._take_seed(seed))
        self._batch.set_instances([self.sample_episode(options)], [self.rules])
        self._needs_reset = False
        return self._observation(), self._step_info()

    def step(self, actions: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray, bool, bool, dict]:
        if self._attached:
            raise RuntimeError("this environment is driven by an AgentVecEnv; step the vector environment instead")
        if self._needs_reset:
            raise RuntimeError("call reset() before step() (and after an episode ends)")
        rewards, terminated, truncated, _ = self._batch.step(np.asarray(actions).reshape(-1))
        info = self._step_info()
        done_terminated, done_truncated = bool(terminated[0]), bool(truncated[0])
        if done_terminated or done_truncated:
            info["episode_metrics"] = self._batch.metrics(0)
            self._needs_reset = True
        return self._observation(), rewards, done_terminated, done_truncated, info

    def _observation(self) -> dict[str, np.ndarray]:
        fov, neighbor_agents = self._batch.world.observe()
        return {"fov": fov, "neighbor_agents": neighbor_agents, "slot_mask": (neighbor_agents >= 0).astype(np.float32)}

    def _step_info(self) -> dict[str, Any]:
        world = self._batch.world
        return {
            "positions": world.positions(),
            "collisions": self._batch.last_collided.copy(),
            "on_goal": world.on_goal(),
            "step": int(self._batch.steps[0]),
        }

    # ------------------------------------------------------------------ state
    @property
    def layout(self) -> RowLayout:
        """The row layout of this environment's agents: one instance of ``num_agents`` rows."""
        return self._layout

    def instance_views(self) -> list[InstanceView]:
        """The live state of this environment's instance, as one :class:`~sb3_sacha.envs.view.InstanceView` (index 0,
        rows ``0 .. num_agents``) in a list, like :meth:`AgentVecEnv.instance_views`."""
        view = batch_views(self._batch, [self._index])[0]
        return [dataclasses.replace(view, index=0, rows=self.layout.slice(0))]

    @property
    def map_shape(self) -> tuple[int, int] | None:
        """(rows, cols) of the maps this environment plays: its grid's, or its sampler's ``shape`` (None when a map
        callable has none)."""
        source = self._map_source
        shape = getattr(source, "shape", None)
        return None if shape is None else (int(shape[0]), int(shape[1]))

    @property
    def instance(self) -> Instance:
        """The current instance (grid, starts, goals, distance maps)."""
        if not self._batch.world.instances:
            raise RuntimeError("call reset() first")
        return self._batch.world.instances[self._index]

    @property
    def positions(self) -> np.ndarray:
        """(n, 2) current cells (row, col)."""
        world = self._batch.world
        if not world.instances:
            raise RuntimeError("call reset() first")
        return world.positions()[world.layout.slice(self._index)]

    def render(self) -> str | np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='ansi' or 'rgb_array'")
            return None
        view = self.instance_views()[0]
        draw = render_ansi if self.render_mode == "ansi" else render_rgb
        return draw(view.grid, view.positions, view.goals)

    # ------------------------------------------------------------------ shared batches
    @property
    def attached(self) -> bool:
        """Whether a vector environment drives this environment's instance (see :meth:`attach`)."""
        return self._attached

    def attach(self, batch: BatchedEpisodes, index: int) -> None:
        """Hand this environment's instance over to instance ``index`` of a shared ``batch`` (what an AgentVecEnv does).

        From then on the vector environment resets and steps the instance (this environment's ``reset`` and ``step``
        raise); this environment draws the instances (:meth:`sample_episode`) and its state reads the shared batch.

        :param batch: the episodes of every instance of the vector environment.
        :param index: this environment's instance in ``batch``.
        """
        self._batch, self._index, self._attached = batch, index, True
