"""The one rollout loop of the package: the benchmark, the demo and ``sb3-sacha render`` all play episodes with it.

:func:`rollout` steps every instance of an :class:`~sb3_sacha.envs.AgentVecEnv` until each has finished its first
episode and records it (:class:`Episode`). :func:`run_episode` plays one episode of a single
:class:`~sb3_sacha.envs.pomapf.POMAPFEnv` through the same loop, and :func:`render_episode` draws it.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sb3_sacha.common.validation import check_positive_int
from sb3_sacha.envs.layout import RowLayout
from sb3_sacha.envs.pictures import check_picture_format, check_picture_size, save_episode
from sb3_sacha.envs.pomapf import POMAPFEnv
from sb3_sacha.evaluation.policies import PolicySource, pomapf_row_observation, resolve_policy, shielded

__all__ = ["Episode", "bind_policy", "render_episode", "rollout", "run_episode"]


@dataclass
class Episode:
    """The first episode of one instance: its paths (n, T + 1, 2), the environment's episode metrics and the instance."""

    paths: np.ndarray
    env_metrics: dict[str, Any] = field(repr=False)
    instance: Any = field(default=None, repr=False)


class _SingleEnv:
    """A :class:`POMAPFEnv` seen as a one-instance batch (rows = its agents) by :func:`rollout`; no reset at the end."""

    def __init__(self, env: POMAPFEnv, seed: int | None) -> None:
        n = env.num_agents
        self.env, self.seed, self.envs = env, seed, [env]
        self.num_envs, self.num_instances = n, 1
        self.layout = RowLayout([n])

    @property
    def positions(self) -> np.ndarray:
        return self.env.positions

    def reset(self) -> dict[str, np.ndarray]:
        obs, _ = self.env.reset(seed=self.seed)
        return pomapf_row_observation(obs, self.env.positions)

    def step(self, actions: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, list[dict[str, Any]]]:
        obs, rewards, terminated, truncated, info = self.env.step(np.asarray(actions).reshape(-1))
        done = bool(terminated or truncated)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if done:
            for row, cell in enumerate(info["positions"]):
                infos[row] = {"terminal_observation": {"position": cell}, "episode_metrics": info["episode_metrics"]}
        return pomapf_row_observation(obs, self.env.positions), rewards, np.full(self.num_envs, done), infos


_FIRST_CHUNK = 1024  # steps of the first trajectory buffer of a rollout


def _grown(trajectory: np.ndarray, cap: int) -> np.ndarray:
    """``trajectory`` copied into a buffer twice as long (at most ``cap`` steps), its rows kept."""
    bigger = np.empty((min(2 * len(trajectory), cap), *trajectory.shape[1:]), dtype=trajectory.dtype)
    bigger[: len(trajectory)] = trajectory
    return bigger


def rollout(venv: Any, policy: Any, active_filter: Any = None, deterministic: bool = True) -> list[Episode | None]:
    """Step every instance of ``venv`` until each has finished its first episode; one :class:`Episode` per instance.

    ``policy.predict`` gets all rows every step; the paths come from the rows' positions, the final cells of a
    finished instance from its terminal observation (the VecEnv has already reset it).

    :param venv: an AgentVecEnv (or a single POMAPFEnv seen as one, as :func:`run_episode` does)
    :param policy: an object with SB3's ``predict(obs, state, episode_start, deterministic)``
    :param active_filter: an ActiveRowsModel, told which rows still belong to running instances, or None
    :param deterministic: passed to ``predict``
    :return: the first episode of every instance (None for one that did not end within its step limit)
    """
    layout: RowLayout = venv.layout
    row_instance = layout.row_instance
    limit = int(max(env.max_episode_steps for env in venv.envs))
    # grown as the episodes run, not sized by the step limit: a limit of 10^11 steps must cost only the steps taken
    trajectory = np.empty((min(limit, _FIRST_CHUNK) + 1, venv.num_envs, 2), dtype=np.int32)
    obs = venv.reset()
    instances = [env.instance for env in venv.envs]
    trajectory[0] = venv.positions
    running = np.ones(venv.num_instances, dtype=bool)
    episodes: list[Episode | None] = [None] * venv.num_instances
    state = None
    for t in range(1, limit + 1):
        if active_filter is not None:
            active_filter.active = running[row_instance]
        actions, state = policy.predict(obs, state, None, deterministic)
        obs, _, dones, infos = venv.step(actions)
        if t == len(trajectory):
            trajectory = _grown(trajectory, limit + 1)
        trajectory[t] = venv.positions
        for b in np.flatnonzero(running & dones[layout.starts]):
            span = layout.slice(int(b))
            rows = range(span.start, span.stop)
            trajectory[t, rows.start : rows.stop] = np.stack([infos[row]["terminal_observation"]["position"] for row in rows])
            paths = trajectory[: t + 1, rows.start : rows.stop].transpose(1, 0, 2).copy()
            episodes[int(b)] = Episode(paths, infos[rows.start]["episode_metrics"], instances[int(b)])
            running[b] = False
        if not running.any():
            break
    return episodes


def bind_policy(policy: Any, env: Any, shield: str | None = None, seed: int | None = None) -> tuple[Any, Any]:
    """A predictor bound to ``env`` and its row filter (None but for a model from a name or a path).

    :param policy: a baseline name, a model path, a :class:`PolicySource`, or an object with ``predict``
    :param env: the POMAPFEnv or AgentVecEnv it acts in
    :param shield: make the actions collision-free with this shield (``pibt`` or ``pibt_swap``), or None
    :param seed: seed of the baselines' and the shield's tie breaks
    :return: (predictor, ActiveRowsModel or None)
    """
    if isinstance(policy, (str, os.PathLike)):
        policy = resolve_policy(os.fspath(policy), shield, env.fov_size, env.num_neighbors)
    if isinstance(policy, PolicySource):
        if shield is not None and policy.shield != shield:
            policy = PolicySource(policy.spec, policy.kind, shield, policy.model)
        return policy.bind(env, seed)
    if not hasattr(policy, "predict"):
        raise TypeError(f"policy must be a name, a model path or an object with predict(), got {type(policy).__name__}")
    if shield is not None:
        return shielded(policy, env, shield, seed), None
    return policy, None


def run_episode(policy: Any, env: POMAPFEnv, seed: int | None = None, deterministic: bool = True,
                shield: str | None = None) -> Episode:
    """One episode of ``policy`` on ``env`` (reset with ``seed``), played by :func:`rollout`.

    :param policy: what :func:`bind_policy` takes
    :param env: the environment; it is not reset after the episode, so ``env.instance`` is the episode's
    :param seed: seed of the reset, of torch (a sampling model) and of the tie breaks
    :param deterministic: a model takes its argmax actions
    :param shield: make the actions collision-free with this shield, or None
    :return: the episode
    """
    if not isinstance(env, POMAPFEnv):
        raise TypeError(f"env must be a POMAPFEnv, got {type(env).__name__}")
    if seed is not None:
        import torch

        torch.manual_seed(seed)
    predictor, active = bind_policy(policy, env, shield, seed)
    episode = rollout(_SingleEnv(env, seed), predictor, active, deterministic)[0]
    if episode is None:  # pragma: no cover - a POMAPFEnv ends its episode at max_episode_steps
        raise RuntimeError(f"the episode did not end within {env.max_episode_steps} steps")
    return episode


def render_episode(policy_or_name: Any, env: POMAPFEnv, out: str | os.PathLike, *, cell_size: int = 12,
                   fov_agent: int | None = None, trails: bool = True, shield: str | None = None, seed: int | None = None,
                   deterministic: bool = True, fps: float = 4.0) -> dict[str, Any]:
    """Run one episode of a policy on ``env`` and draw it to ``out`` (:func:`~sb3_sacha.envs.pictures.save_episode`).

    :param policy_or_name: a baseline name, a model zip path, a PolicySource or a model
    :param env: the environment
    :param out: ``.gif`` one frame per time step (T + 1), ``.png`` / ``.svg`` the final state with the trails
    :param cell_size: pixels per cell
    :param fov_agent: shade this agent's field of view, or None
    :param trails: draw the agents' trails
    :param shield: make the actions collision-free with this shield, or None
    :param seed: seed of the reset and of the policy
    :param deterministic: a model takes its argmax actions
    :param fps: GIF frames per second
    :return: ``{"paths": (n, T + 1, 2), "metrics": the environment's episode metrics, "out": Path}``
    """
    out = Path(out)
    check_picture_format(out)
    check_positive_int("cell_size", cell_size)
    if env.map_shape is not None:
        check_picture_size(env.map_shape, int(cell_size))
    if isinstance(fps, bool) or not isinstance(fps, (int, float, np.number)) or not math.isfinite(fps) or fps <= 0:
        raise ValueError(f"fps must be a positive finite number, got {fps!r}")
    if fov_agent is not None and not 0 <= fov_agent < env.num_agents:
        raise ValueError(f"--fov agent {fov_agent} out of range for {env.num_agents} agents")
    episode = run_episode(policy_or_name, env, seed, deterministic, shield)
    fov = None if fov_agent is None else (int(fov_agent), env.fov_size)
    save_episode(out, episode.instance.grid, episode.instance.goals, episode.paths, int(cell_size), trails, fov, fps)
    return {"paths": episode.paths, "metrics": episode.env_metrics, "out": out}
