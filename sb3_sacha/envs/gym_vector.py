"""``AgentGymVectorEnv``: the ``gymnasium.vector.VectorEnv`` face of :class:`~sb3_sacha.envs.vec_env.AgentVecEnv`.

The rows are the same (every agent of every MAPF instance is one row); only the API differs: gymnasium's
``reset(seed, options) -> (obs, infos)`` and ``step(actions) -> (obs, rewards, terminations, truncations, infos)``
with infos as a dict of per-row arrays, and same-step autoreset (``metadata["autoreset_mode"]`` is
:attr:`gymnasium.vector.AutoresetMode.SAME_STEP`): when an instance ends, all its rows are reset within that step
and, as in :class:`gymnasium.vector.SyncVectorEnv`, ``infos["final_obs"]`` (an object array of per-row observation
dicts) and ``infos["final_info"]`` hold the finished episode's last observation and info, masked by
``infos["_final_obs"]`` / ``infos["_final_info"]``.

(``AgentVecEnv`` is the SB3 ``VecEnv``, ``AgentGymVectorEnv`` the gymnasium ``VectorEnv``.)
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, cast

import gymnasium as gym
import numpy as np
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from sb3_sacha.envs.vec_env import AgentVecEnv

__all__ = ["AgentGymVectorEnv"]

#: Keys of an SB3 step info that the gymnasium API carries elsewhere (``final_obs``, the ``truncations`` array).
_TERMINAL_OBS = "terminal_observation"
_TIME_LIMIT = "TimeLimit.truncated"
#: Keys of an SB3 step info left out of ``final_info``: the above, and the row layout (one object for all rows).
_NOT_FINAL = (_TERMINAL_OBS, _TIME_LIMIT, "row_layout")

Obs = dict[str, np.ndarray]


def _final_info(info: dict[str, Any]) -> dict[str, Any]:
    """``final_info`` of one finished row: its SB3 info minus the keys the gymnasium API carries itself and the layout.

    ``episode_metrics`` keeps its scalar entries only: its per-agent arrays have one length per instance, and
    gymnasium stacks info values over rows (each row has its own ``completion_time`` and ``episode["r"]``).
    """
    final = {key: value for key, value in info.items() if key not in _NOT_FINAL}
    metrics = final.get("episode_metrics")
    if isinstance(metrics, dict):
        final["episode_metrics"] = {key: value for key, value in metrics.items() if np.ndim(value) == 0}
    return final


class AgentGymVectorEnv(VectorEnv):
    """Gymnasium vector environment over MAPF instances in which every agent is one row (``num_envs`` = agents).

    It drives an :class:`AgentVecEnv` (all instances stepped in one vectorised call); the spaces are its per-row
    ``Dict`` observation space and ``Discrete(5)``, batched with :func:`gymnasium.vector.utils.batch_space`.
    ``terminations[row]`` is True when the row's instance has every agent on its goal, ``truncations[row]`` when it
    reached its step limit. ``final_info`` holds, per finished row, ``episode`` (``r``, ``l``, ``t``),
    ``completion_time``, ``instance`` (the row's instance) and the scalar ``episode_metrics`` (success, steps,
    avg_step, collisions, ...); the row layout is ``vec_env.layout``.

    ``render()`` returns one frame per instance (not per row). Partial resets (``options["reset_mask"]``) are not
    supported: instances reset themselves when they end.

    :param env_fns: callables that each build one :class:`~sb3_sacha.envs.pomapf.POMAPFEnv`.
    """

    vec_env: AgentVecEnv

    def __init__(self, env_fns: Sequence[Callable[[], gym.Env]]) -> None:
        self._bind(AgentVecEnv(env_fns))

    @classmethod
    def from_vec_env(cls, vec_env: AgentVecEnv) -> AgentGymVectorEnv:
        """Wrap an existing :class:`AgentVecEnv` (both then share the same rows and state)."""
        if not isinstance(vec_env, AgentVecEnv):
            raise TypeError(f"expected an AgentVecEnv, got {type(vec_env).__name__}")
        self = cls.__new__(cls)
        self._bind(vec_env)
        return self

    def _bind(self, vec_env: AgentVecEnv) -> None:
        self.vec_env = vec_env
        self.num_envs = vec_env.num_envs
        self.single_observation_space = vec_env.observation_space
        self.single_action_space = vec_env.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.metadata = {**vec_env.envs[0].metadata, "autoreset_mode": AutoresetMode.SAME_STEP}
        self.render_mode = vec_env.render_mode
        self.closed = False

    # ------------------------------------------------------------------ gymnasium vector API
    def reset(
        self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Obs, dict[str, Any]]:
        """Reset every instance.

        :param seed: ``None`` (no reseeding), an ``int`` (row ``i`` gets ``seed + i``; an instance draws from the seed
            of its first row, as :meth:`AgentVecEnv.seed`) or one seed per row.
        :param options: reset options of every environment (``grid``, ``starts``, ``goals``).
        """
        if options is not None and "reset_mask" in options:
            raise ValueError(f"{type(self).__name__} does not support partial resets (options['reset_mask']): "
                             "instances reset automatically when they end")
        if isinstance(seed, (int, np.integer)):
            self.vec_env.seed(int(seed))
        elif seed is not None:
            self.vec_env.seed_rows(list(seed))
        if options is not None:
            self.vec_env.set_options(options)
        obs = cast(Obs, self.vec_env.reset())
        infos: dict[str, Any] = {}
        for row, info in enumerate(self.vec_env.reset_infos):
            if info:
                infos = self._add_info(infos, info, row)
        return obs, infos

    def step(
        self, actions: np.ndarray
    ) -> tuple[Obs, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        vec_obs, rewards, dones, row_infos = self.vec_env.step(np.asarray(actions))
        obs = cast(Obs, vec_obs)
        terminations = np.zeros(self.num_envs, dtype=bool)
        truncations = np.zeros(self.num_envs, dtype=bool)
        infos: dict[str, Any] = {}
        for row, info in enumerate(row_infos):
            if not info:
                continue
            if dones[row]:
                truncated = bool(info.get(_TIME_LIMIT, False))
                truncations[row], terminations[row] = truncated, not truncated
                infos = self._add_info(infos, {"final_obs": info[_TERMINAL_OBS], "final_info": _final_info(info)}, row)
            else:
                infos = self._add_info(infos, info, row)
        return obs, rewards, terminations, truncations, infos

    def render(self) -> tuple[Any, ...] | None:
        """One frame per instance (text or RGB array, after the environments' ``render_mode``)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; build the environments with render_mode='ansi' "
                            "or 'rgb_array'")
            return None
        return tuple(env.render() for env in self.vec_env.envs)

    def close_extras(self, **kwargs: Any) -> None:
        self.vec_env.close()

    # ------------------------------------------------------------------ sub-environment access (per row)
    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        """Call method ``name`` once per environment (a row gets its environment's result), or read the attribute."""
        values = self.vec_env.get_attr(name)
        if any(callable(value) for value in values):
            return tuple(self.vec_env.env_method(name, *args, **kwargs))
        return tuple(values)

    def get_attr(self, name: str) -> tuple[Any, ...]:
        """Attribute ``name`` of every row's environment."""
        return tuple(self.vec_env.get_attr(name))

    def set_attr(self, name: str, values: list[Any] | tuple[Any, ...] | Any) -> None:
        """Set ``name`` on every environment; a list or tuple gives one value per row (equal within an instance)."""
        if not isinstance(values, (list, tuple)):
            self.vec_env.set_attr(name, values)
            return
        if len(values) != self.num_envs:
            raise ValueError(f"values must hold one value per row ({self.num_envs}), got {len(values)}")
        for k, rows in enumerate(self.vec_env.layout.slices()):
            value = values[rows.start]
            if not all(data_equivalence(other, value, exact=True) for other in values[rows]):
                raise ValueError(f"rows {rows.start}..{rows.stop - 1} share environment {k} but got different values")
            self.vec_env.set_attr(name, value, indices=rows.start)

