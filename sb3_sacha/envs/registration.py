"""Gymnasium ids: ``POMAPF-v0`` (a fresh random map and instance at every reset) and ``POMAPF-MovingAI-v0``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym

from sb3_sacha.envs.maps import check_scen_matches_map, load_map, read_scen
from sb3_sacha.envs.pomapf import POMAPFEnv
from sb3_sacha.envs.samplers import RandomGridSampler

RANDOM_ENV_ID = "POMAPF-v0"
MOVINGAI_ENV_ID = "POMAPF-MovingAI-v0"


def make_random_pomapf(
    num_agents: int = 4,
    map_size: int | tuple[int, int] = 10,
    density: float | None = None,
    max_episode_steps: int = 256,
    **kwargs: Any,
) -> POMAPFEnv:
    """``num_agents`` agents on a new random ``map_size`` map at every reset; ``density=None`` samples it (Sec. VI-A)."""
    sampler = RandomGridSampler(map_size, density)
    return POMAPFEnv(sampler, num_agents=num_agents, max_episode_steps=max_episode_steps, **kwargs)


def make_movingai_pomapf(
    map: str | Path,  # noqa: A002 - the MovingAI term
    scen: str | Path,
    num_agents: int | None = None,
    max_episode_steps: int = 256,
    **kwargs: Any,
) -> POMAPFEnv:
    """The instance "first ``num_agents`` agents of ``scen``" on a MovingAI ``map`` (path or name)."""
    grid = load_map(map)
    scenario = read_scen(scen)
    check_scen_matches_map(scenario, grid)
    n = len(scenario.starts) if num_agents is None else int(num_agents)
    if n > len(scenario.starts):
        raise ValueError(f"{scen}: asked for {n} agents, the scenario holds {len(scenario.starts)}")
    return POMAPFEnv(grid, scenario.starts[:n], scenario.goals[:n], max_episode_steps=max_episode_steps, **kwargs)


def register_envs() -> None:
    """Register the ids once (idempotent)."""
    for env_id, entry_point in (
        (RANDOM_ENV_ID, "sb3_sacha.envs.registration:make_random_pomapf"),
        (MOVINGAI_ENV_ID, "sb3_sacha.envs.registration:make_movingai_pomapf"),
    ):
        if env_id not in gym.registry:
            # The step limit is the environment's own (it reports it in its metrics), so no TimeLimit wrapper.
            gym.register(id=env_id, entry_point=entry_point, disable_env_checker=True, order_enforce=False)


def make_pomapf(env_id: str, **kwargs: Any) -> POMAPFEnv:
    """Build a registered MAPF environment unwrapped, passing every keyword (``max_episode_steps`` included) to it.

    ``gymnasium.make(env_id, max_episode_steps=...)`` would instead keep the keyword for its own ``TimeLimit``
    wrapper, so the environment's episode metrics would not know the limit; this helper avoids that.
    """
    register_envs()
    try:
        spec = gym.spec(env_id)
    except gym.error.Error as error:
        raise ValueError(f"unknown environment id {env_id!r}: {error}") from error
    entry_point = spec.entry_point
    creator = gym.envs.registration.load_env_creator(entry_point) if isinstance(entry_point, str) else entry_point
    env = creator(**{**spec.kwargs, **kwargs})
    if not isinstance(env, POMAPFEnv):
        raise TypeError(f"{env_id!r} does not build a POMAPFEnv")
    return env
