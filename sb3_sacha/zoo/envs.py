"""The VecEnvs the zoo trains, evaluates and enjoys on: AgentVecEnvs of POMAPF ids, or the curriculum env."""

from __future__ import annotations

from typing import Any, cast

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from sb3_sacha.common.curriculum import Task
from sb3_sacha.envs.registration import CURRICULUM_ENV_ID, RANDOM_ENV_ID, make_mapf_vec_env
from sb3_sacha.envs.vec_env import AgentVecEnv
from sb3_sacha.zoo.config import ZooConfigError

#: rl-zoo's evaluation environment (its EvalCallback) is seeded with the training seed + this offset, so that its
#: instances differ from the training ones
EVAL_ENV_SEED_OFFSET = 1_000_003
#: CurriculumVecEnv keywords that a single-task (evaluation) env does not take
_CURRICULUM_ONLY = frozenset({"num_rows", "epoch_steps", "tasks", "seed"})


def task_kwargs(env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """``POMAPF-v0`` keywords of the curriculum's first task (for evaluation and enjoy)."""
    kwargs = {key: value for key, value in env_kwargs.items() if key not in _CURRICULUM_ONLY}
    if env_kwargs.get("tasks"):
        first = Task.parse(list(env_kwargs["tasks"])[0])
        kwargs.update(num_agents=first.num_agents, map_size=first.map_size)
    kwargs.setdefault("num_agents", 2)
    kwargs.setdefault("map_size", 10)
    return kwargs


def make_agent_vec_env(env_id: str, instances: int, env_kwargs: dict[str, Any], seed: int | None) -> AgentVecEnv:
    """``instances`` environments of the registered id ``env_id`` (built with ``env_kwargs``), one row per agent.

    For ``POMAPF-Curriculum-v0`` (evaluation and enjoy) the environments play the curriculum's first task.
    """
    if env_id == CURRICULUM_ENV_ID:
        env_id, env_kwargs = RANDOM_ENV_ID, task_kwargs(env_kwargs)
    return cast(AgentVecEnv, make_train_env(env_id, instances, env_kwargs, seed))


def make_train_env(env_id: str, instances: int, env_kwargs: dict[str, Any], seed: int | None) -> VecEnv:
    """The training env of :func:`~sb3_sacha.envs.registration.make_mapf_vec_env` (a CurriculumVecEnv for
    ``POMAPF-Curriculum-v0``, else an AgentVecEnv); a bad id or keyword raises :class:`ZooConfigError`."""
    try:
        return make_mapf_vec_env(env_id, instances, env_kwargs, seed)
    except (TypeError, ValueError, FileNotFoundError) as error:
        raise ZooConfigError(f"{env_id} with env_kwargs {env_kwargs}: {error}") from error


class _InstanceDones(np.ndarray):
    """Per-row dones whose truth value is "every row done" (rl-zoo's enjoy tests ``if done`` with one env)."""

    def __bool__(self) -> bool:
        return bool(self.view(np.ndarray).all())


class EnjoyVecEnv(VecEnvWrapper):
    """An AgentVecEnv for rl-zoo's enjoy loop: ``done`` is true when the (single) instance ended, and
    ``render("human")`` prints the text rendering."""

    def reset(self) -> VecEnvObs:
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        return obs, rewards, np.asarray(dones).view(_InstanceDones), infos

    def render(self, mode: str | None = None) -> Any:
        if mode == "human":
            print(self.venv.render("ansi"), end="\n\n")
            return None
        return self.venv.render(mode)


def create_test_env(env_id: str, n_envs: int = 1, stats_path: str | None = None, seed: int = 0, log_dir: str | None = None,
                    should_render: bool = True, hyperparams: dict[str, Any] | None = None,
                    env_kwargs: dict[str, Any] | None = None, **_: Any) -> VecEnv:
    """rl-zoo's ``create_test_env`` for MAPF ids: ``n_envs`` instances (text rendering when ``should_render``)."""
    kwargs = dict(env_kwargs or {})
    if kwargs.get("render_mode") == "human" or (should_render and "render_mode" not in kwargs):
        kwargs["render_mode"] = "ansi"
    if not should_render:
        kwargs.pop("render_mode", None)
    return EnjoyVecEnv(make_agent_vec_env(env_id, n_envs, kwargs, seed))


__all__ = ["EVAL_ENV_SEED_OFFSET", "EnjoyVecEnv", "create_test_env", "make_agent_vec_env",
           "make_train_env", "task_kwargs"]
