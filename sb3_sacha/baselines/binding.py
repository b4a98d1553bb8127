"""Binding a privileged scripted policy to the environment it acts in: the live state of each instance.

The state is read through the environments' public :meth:`~sb3_sacha.envs.AgentVecEnv.instance_views`
(:class:`~sb3_sacha.envs.view.InstanceView`: rows, map, goals, distance maps, positions, step).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from sb3_sacha.envs.pomapf import POMAPFEnv
from sb3_sacha.envs.vec_env import AgentVecEnv
from sb3_sacha.envs.view import InstanceView

__all__ = ["BoundPolicy", "InstanceView", "ScriptedPolicy", "instance_views", "unwrap_env"]


def unwrap_env(env: Any, owner: str) -> POMAPFEnv | AgentVecEnv:
    """The :class:`POMAPFEnv` or :class:`AgentVecEnv` under gymnasium or VecEnv wrappers; TypeError otherwise."""
    if isinstance(env, VecEnv) and not isinstance(env, AgentVecEnv):
        env = env.unwrapped  # a VecEnvWrapper
    elif not isinstance(env, VecEnv) and hasattr(env, "unwrapped"):
        env = env.unwrapped  # a gymnasium wrapper
    if not isinstance(env, (POMAPFEnv, AgentVecEnv)):
        raise TypeError(f"{owner} needs a POMAPFEnv or an AgentVecEnv, got {type(env).__name__}")
    return env


def instance_views(env: POMAPFEnv | AgentVecEnv) -> list[InstanceView]:
    """One view per instance: a single one for a POMAPFEnv (rows = its agents), one per sub-environment otherwise."""
    return env.instance_views()


class BoundPolicy:
    """Base of the policies that read the state of the environment they are bound to and plan instance by instance.

    It unwraps ``env`` (:func:`unwrap_env`, the TypeError naming the subclass) and keeps ``seed`` (an int; None
    draws one) and a running generator seeded with it. The observation a bound policy is given is not what it
    plans from, so it must be bound to the environment that produced that observation.

    :param env: a :class:`~sb3_sacha.envs.POMAPFEnv` (one row per agent) or an :class:`~sb3_sacha.envs.AgentVecEnv`
        (one row per agent of every sub-environment); gymnasium and VecEnv wrappers around either are unwrapped.
    :param seed: seed of the policy's random draws.
    """

    def __init__(self, env: Any, seed: int | None = None) -> None:
        self.env: POMAPFEnv | AgentVecEnv = unwrap_env(env, type(self).__name__)
        self.seed = int(np.random.SeedSequence(seed).entropy)  # type: ignore[arg-type]
        self.rng = np.random.default_rng(self.seed)

    def each_instance(self, plan: Callable[[InstanceView], np.ndarray],
                      views: Sequence[InstanceView] | None = None) -> np.ndarray:
        """(rows,) int64: ``plan(view)`` written into the rows of each instance (``views`` defaults to all of them)."""
        views = self.env.instance_views() if views is None else views
        out = np.empty(views[-1].rows.stop, dtype=np.int64)
        for view in views:
            out[view.rows] = plan(view)
        return out


class ScriptedPolicy(BoundPolicy):
    """A :class:`BoundPolicy` whose actions depend on the environment's state alone, with SB3's ``predict``.

    A subclass defines :meth:`instance_actions`; :meth:`actions` runs it once per instance and ``predict`` ignores
    the observation and returns the ``state`` it was given.
    """

    def instance_actions(self, view: InstanceView, deterministic: bool, episode_start: np.ndarray | None) -> np.ndarray:
        """(agents,) int64 actions of the instance of ``view``."""
        raise NotImplementedError

    def actions(self, deterministic: bool = True, episode_start: np.ndarray | None = None) -> np.ndarray:
        """Actions for the environment's current state: (n,) for a POMAPFEnv, (num_envs,) for an AgentVecEnv."""
        return self.each_instance(lambda view: self.instance_actions(view, deterministic, episode_start))

    def predict(
        self,
        observation: Any,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """SB3-style ``predict``: ``(actions, state)``; ``observation`` is ignored (see the class docstring)."""
        return self.actions(deterministic, episode_start), state
