"""Gymnasium ids and the one place that maps an id to an environment.

``POMAPF-v0`` (a fresh random map and instance at every reset), ``POMAPF-MovingAI-v0`` and ``POMAPF-Curriculum-v0``
(the curriculum of Section VI-A; ``gymnasium.make`` gives one instance of its first task, :func:`make_mapf_vec_env`
the :class:`~sb3_sacha.envs.curriculum_vec_env.CurriculumVecEnv`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from functools import partial
from pathlib import Path
from typing import Any, cast

import gymnasium as gym
from stable_baselines3.common.vec_env import VecEnv

from sb3_sacha.common.curriculum import Task, TaskLike
from sb3_sacha.envs.maps import check_scen_matches_map, load_map, read_scen
from sb3_sacha.envs.pomapf import POMAPFEnv
from sb3_sacha.envs.samplers import RandomGridSampler
from sb3_sacha.envs.vec_env import AgentVecEnv

RANDOM_ENV_ID = "POMAPF-v0"
MOVINGAI_ENV_ID = "POMAPF-MovingAI-v0"
CURRICULUM_ENV_ID = "POMAPF-Curriculum-v0"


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


def make_curriculum_task_env(num_rows: int = 64, num_agents: int = 2, map_size: int = 10, density: float | None = None,
                             epoch_steps: int | None = None, tasks: Iterable[TaskLike] | None = None,
                             **kwargs: Any) -> POMAPFEnv:
    """``gymnasium.make`` entry point of ``POMAPF-Curriculum-v0``: one instance of the first task.

    The curriculum itself needs many instances: :class:`~sb3_sacha.envs.curriculum_vec_env.CurriculumVecEnv` (what
    :func:`make_mapf_vec_env` builds for the id) takes the same keywords.
    """
    del num_rows, epoch_steps
    first = Task(num_agents, map_size) if tasks is None else Task.parse(next(iter(tasks)))
    return make_random_pomapf(first.num_agents, first.map_size, density, **kwargs)


def register_envs() -> None:
    """Register the ids once (idempotent)."""
    for env_id, entry_point in (
        (RANDOM_ENV_ID, "sb3_sacha.envs.registration:make_random_pomapf"),
        (MOVINGAI_ENV_ID, "sb3_sacha.envs.registration:make_movingai_pomapf"),
        (CURRICULUM_ENV_ID, "sb3_sacha.envs.registration:make_curriculum_task_env"),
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
    env = cast("Callable[..., Any]", creator)(**{**spec.kwargs, **kwargs})
    if not isinstance(env, POMAPFEnv):
        raise TypeError(f"{env_id!r} does not build a POMAPFEnv")
    return env


def make_mapf_vec_env(env_id: str, instances: int = 1, env_kwargs: dict[str, Any] | None = None,
                      seed: int | None = None) -> VecEnv:
    """The VecEnv of a registered MAPF id: the one function that maps ids to environments.

    ``POMAPF-Curriculum-v0`` gives a :class:`~sb3_sacha.envs.curriculum_vec_env.CurriculumVecEnv` built with
    ``env_kwargs`` and ``seed`` (its rows come from ``env_kwargs["num_rows"]``; ``instances`` does not apply); any
    other id an :class:`~sb3_sacha.envs.AgentVecEnv` of ``instances`` environments built by :func:`make_pomapf`
    with ``env_kwargs``, seeded with ``seed`` when one is given.
    """
    kwargs = dict(env_kwargs or {})
    if env_id == CURRICULUM_ENV_ID:
        # imported here: the curriculum env builds its instances with make_random_pomapf from this module
        from sb3_sacha.envs.curriculum_vec_env import CurriculumVecEnv

        return CurriculumVecEnv(**kwargs, seed=seed)
    venv = AgentVecEnv([partial(make_pomapf, env_id, **kwargs) for _ in range(instances)])
    if seed is not None:
        venv.seed(seed)
    return venv
