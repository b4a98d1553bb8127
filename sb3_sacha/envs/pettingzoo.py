"""A PettingZoo ``ParallelEnv`` view of :class:`~sb3_sacha.envs.POMAPFEnv`: one named agent per MAPF agent.

PettingZoo is optional (``pip install 'sb3-sacha[extra]'``); importing this module without it raises an
ImportError that says so.
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np
from gymnasium import spaces

try:
    from pettingzoo import ParallelEnv
except ImportError as error:  # pragma: no cover - depends on the installation
    raise ImportError(
        "sb3_sacha.envs.pettingzoo needs PettingZoo, an optional dependency: pip install 'sb3-sacha[extra]' "
        "(or pip install pettingzoo)"
    ) from error

from sb3_sacha.envs.config import N_ACTIONS
from sb3_sacha.envs.pomapf import RESET_OPTIONS, POMAPFEnv, agent_observation_space
from sb3_sacha.envs.registration import RANDOM_ENV_ID, make_pomapf
from sb3_sacha.envs.vec_env import INT_HIGH

__all__ = ["POMAPFParallelEnv", "parallel_env"]


class POMAPFParallelEnv(ParallelEnv):
    """PettingZoo's parallel API over a :class:`POMAPFEnv`: agents ``"agent_0"``, ``"agent_1"``, ...

    Each agent observes its own slice of the POMAPFEnv observation (``fov`` (K, 3, L, L), ``neighbor_agents`` (K,),
    ``slot_mask`` (K,)) and acts in ``Discrete(5)`` (up, down, left, right, stay). Rewards, terminations and
    truncations are the POMAPFEnv's, per agent. All agents finish together: terminated when all stand on their
    goals, truncated at the step limit. ``agents`` is then empty until the next ``reset``. ``infos[agent]``
    holds the agent's ``position``, ``collision`` and ``on_goal``, the episode's ``step``, and, at the end,
    ``episode_metrics``. ``state()`` is the (n, 4) int64 array of every agent's (row, col) position and goal.

    ``reset(options=...)`` passes the POMAPFEnv's options (``grid``, ``starts``, ``goals``) and ignores any other
    key (PettingZoo's API test passes arbitrary options).

    :param env: the POMAPFEnv (gymnasium wrappers around it are unwrapped); it must not be driven by an AgentVecEnv.
    """

    metadata = {"render_modes": ["ansi", "rgb_array"], "name": "pomapf_v0", "is_parallelizable": True}

    def __init__(self, env: POMAPFEnv) -> None:
        env = cast(POMAPFEnv, env.unwrapped) if hasattr(env, "unwrapped") else env  # checked just below
        if not isinstance(env, POMAPFEnv):
            raise TypeError(f"POMAPFParallelEnv needs a POMAPFEnv, got {type(env).__name__}")
        self.env = env
        self.render_mode = env.render_mode
        self.possible_agents = [f"agent_{i}" for i in range(env.num_agents)]
        self.agents: list[str] = []
        self._index = {name: i for i, name in enumerate(self.possible_agents)}
        space = spaces.Dict(agent_observation_space(env.num_neighbors, env.fov_size, env.num_agents))
        self.observation_spaces = {name: space for name in self.possible_agents}
        self.action_spaces = {name: spaces.Discrete(N_ACTIONS) for name in self.possible_agents}
        self.state_space = spaces.Box(0, INT_HIGH, shape=(env.num_agents, 4), dtype=np.int64)

    def observation_space(self, agent: str) -> spaces.Space:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self.action_spaces[agent]

    # ------------------------------------------------------------------ parallel API
    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
        env_options = {key: value for key, value in (options or {}).items() if key in RESET_OPTIONS} or None
        obs, info = self.env.reset(seed=seed, options=env_options)
        if seed is not None:
            for i, name in enumerate(self.possible_agents):
                self.action_spaces[name].seed(seed + i)
        self.agents = list(self.possible_agents)
        return self._split(obs), self._infos(info)

    def step(self, actions: dict[str, Any]) -> tuple[dict[str, Any], dict[str, float], dict[str, bool], dict[str, bool],
                                                     dict[str, Any]]:
        if not self.agents:
            raise RuntimeError("the episode has ended (no agents left); call reset()")
        unknown = sorted(set(actions) - set(self.agents))
        if unknown:
            raise ValueError(f"actions for unknown or finished agents {unknown}; live agents: {self.agents}")
        missing = [name for name in self.agents if name not in actions]
        if missing:
            raise ValueError(f"no action for agents {missing}: every live agent acts at every step")
        joint = np.array([int(actions[name]) for name in self.possible_agents], dtype=np.int64)
        obs, rewards, terminated, truncated, info = self.env.step(joint)
        names = self.possible_agents
        out = (self._split(obs), {name: float(rewards[i]) for i, name in enumerate(names)},
               dict.fromkeys(names, bool(terminated)), dict.fromkeys(names, bool(truncated)), self._infos(info))
        if terminated or truncated:
            self.agents = []
        return out

    def render(self) -> str | np.ndarray | None:
        return self.env.render()

    def state(self) -> np.ndarray:
        (view,) = self.env.instance_views()
        return np.concatenate([view.positions, view.goals], axis=1).astype(np.int64)

    def close(self) -> None:
        self.env.close()

    # ------------------------------------------------------------------ helpers
    def _split(self, obs: dict[str, np.ndarray]) -> dict[str, dict[str, np.ndarray]]:
        return {name: {key: value[i] for key, value in obs.items()} for i, name in enumerate(self.possible_agents)}

    def _infos(self, info: dict[str, Any]) -> dict[str, dict[str, Any]]:
        out = {}
        for i, name in enumerate(self.possible_agents):
            entry = {"position": info["positions"][i], "collision": bool(info["collisions"][i]),
                     "on_goal": bool(info["on_goal"][i]), "step": info["step"]}
            if "episode_metrics" in info:
                entry["episode_metrics"] = info["episode_metrics"]
            out[name] = entry
        return out


def parallel_env(env_id: str = RANDOM_ENV_ID, **kwargs: Any) -> POMAPFParallelEnv:
    """A :class:`POMAPFParallelEnv` over ``make_pomapf(env_id, **kwargs)`` (``POMAPF-v0`` by default)."""
    return POMAPFParallelEnv(make_pomapf(env_id, **kwargs))
