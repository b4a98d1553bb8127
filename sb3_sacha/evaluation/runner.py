"""Batched rollouts of the evaluation protocol: every instance of a setting in one :class:`AgentVecEnv`.

A *setting* is (map, number of agents); its instances are the first n agents of each of its scenario files.
All instances are stepped together by :func:`~sb3_sacha.evaluation.rollouts.rollout` and the policy is called once
per step for all their agents; an instance that finishes leaves the batch of the model (its rows stay), and only its
first episode is recorded.
"""

from __future__ import annotations

import contextlib
import functools
import os
import time
import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sb3_sacha.common.validation import check_positive_int
from sb3_sacha.envs.config import DEFAULT_VERTEX_CONFLICTS
from sb3_sacha.envs.episodes import BatchedEpisodes
from sb3_sacha.envs.instances import validate_instance
from sb3_sacha.envs.maps import check_scen_matches_map, load_map, read_scen
from sb3_sacha.envs.pomapf import POMAPFEnv
from sb3_sacha.envs.vec_env import AgentVecEnv
from sb3_sacha.evaluation.metrics import EpisodeMetrics, aggregate, judge_paths, validate_paths
from sb3_sacha.evaluation.paper import paper_avg_step
from sb3_sacha.evaluation.policies import PolicySource
from sb3_sacha.evaluation.rollouts import Episode, rollout
from sb3_sacha.evaluation.solutions import make_solution

__all__ = ["EnvSettings", "Episode", "Setting", "build_envs", "check_settings", "rollout", "run_setting", "run_settings",
           "setting_seed"]


@dataclass(frozen=True)
class EnvSettings:
    """Observation settings of the environments (they must match the model's) and their vertex-conflict rule."""

    fov_size: int = 9
    num_neighbors: int = 3
    heuristic_norm: str = "relative"
    vertex_conflicts: str = DEFAULT_VERTEX_CONFLICTS

    def __post_init__(self) -> None:
        for name in ("fov_size", "num_neighbors"):
            check_positive_int(f"EnvSettings: {name}", getattr(self, name))
        BatchedEpisodes(int(self.fov_size), int(self.num_neighbors), self.heuristic_norm, self.vertex_conflicts)


@dataclass(frozen=True)
class Setting:
    """One row of the results: a map, a number of agents, its scenario files and the step limit."""

    map_name: str
    map_path: Path
    n_agents: int
    scen_paths: tuple[Path, ...]
    max_steps: int
    index: int = 0  # position in the protocol: the order of the results (seeds derive from map and agents, not from it)


def build_envs(setting: Setting, env_settings: EnvSettings) -> list[POMAPFEnv]:
    """One POMAPFEnv per scenario file, pinned to the instance "first n agents of the file"."""
    grid = load_map(setting.map_path)
    envs = []
    for scen_path in setting.scen_paths:
        scenario = read_scen(scen_path)
        try:
            check_scen_matches_map(scenario, grid)
        except ValueError as error:
            raise ValueError(f"{scen_path}: {error}") from None
        if scenario.n_agents < setting.n_agents:
            raise ValueError(f"{scen_path}: holds {scenario.n_agents} agents, {setting.n_agents} asked for")
        n = setting.n_agents
        try:
            env = POMAPFEnv(grid, scenario.starts[:n], scenario.goals[:n], max_episode_steps=setting.max_steps,
                            fov_size=env_settings.fov_size, num_neighbors=env_settings.num_neighbors,
                            heuristic_norm=env_settings.heuristic_norm, vertex_conflicts=env_settings.vertex_conflicts)
        except ValueError as error:
            raise ValueError(f"{scen_path}: {error}") from None
        envs.append(env)
    return envs


def _same(env: POMAPFEnv) -> POMAPFEnv:
    return env


def setting_seed(setting: Setting, seed: int | None) -> int | None:
    """The seed of one setting: ``(seed + crc32("{map}:{n_agents}")) mod 2**32``.

    It depends on the setting itself, not on its position in the run, so a setting gives the same results whatever
    else was asked (``--agents 4`` and ``--agents 3,4``), in any order, with any number of workers, and resumed.
    """
    if seed is None:
        return None
    return (int(seed) + zlib.crc32(f"{setting.map_name}:{setting.n_agents}".encode())) % 2**32


def check_settings(settings: Sequence[Setting]) -> None:
    """Check every file of ``settings`` before anything runs; ValueError naming the first bad file (and line/agent).

    Every map is parsed, every scenario file read and compared with its map, and the instance of the largest number
    of agents of each scenario file validated (starts and goals on free cells, distinct, each goal reachable: the
    instances of fewer agents are its prefixes). The observation settings are checked by :class:`EnvSettings`.
    """
    grids: dict[Path, np.ndarray] = {}
    largest: dict[tuple[Path, Path], int] = {}
    for setting in settings:
        if setting.map_path not in grids:
            grids[setting.map_path] = load_map(setting.map_path)
        for scen_path in setting.scen_paths:
            key = (setting.map_path, scen_path)
            largest[key] = max(largest.get(key, 0), setting.n_agents)
    scenarios: dict[Path, Any] = {}
    for (map_path, scen_path), n in largest.items():
        if scen_path not in scenarios:
            scenarios[scen_path] = read_scen(scen_path)
        scenario, grid = scenarios[scen_path], grids[map_path]
        try:
            check_scen_matches_map(scenario, grid)
        except ValueError as error:
            raise ValueError(f"{scen_path}: {error} ({map_path})") from None
        if scenario.n_agents < n:
            raise ValueError(f"{scen_path}: holds {scenario.n_agents} agents, {n} asked for")
        try:
            validate_instance(grid, scenario.starts[:n], scenario.goals[:n])
        except ValueError as error:
            raise ValueError(f"{scen_path}: {error} (on {map_path.name})") from None


def run_setting(
    setting: Setting,
    source: PolicySource,
    env_settings: EnvSettings = EnvSettings(),
    seed: int | None = None,
    deterministic: bool = True,
    keep_solutions: bool = False,
) -> dict[str, Any]:
    """Run every instance of ``setting``; the result row (metrics judged from the recorded paths) plus, with
    ``keep_solutions``, ``"solutions"``: the solution records of the episodes (see ``solutions.py``)."""
    began = time.perf_counter()
    seed = setting_seed(setting, seed)
    if seed is not None:
        import torch

        torch.manual_seed(seed)
    envs = build_envs(setting, env_settings)
    venv = AgentVecEnv([functools.partial(_same, env) for env in envs])
    if seed is not None:
        venv.seed(seed)
    policy, active = source.bind(venv, seed)
    episodes = rollout(venv, policy, active, deterministic)
    wall = time.perf_counter() - began
    judged: list[EpisodeMetrics] = []
    solutions, violations, mismatches, collisions, agent_steps = [], 0, 0, 0, 0
    for env, scen, episode in zip(envs, setting.scen_paths, episodes):
        if episode is None:  # pragma: no cover - every instance ends by max_steps
            raise RuntimeError(f"{scen}: the episode did not end within {setting.max_steps} steps")
        solution = make_solution(setting.map_name, scen, setting.max_steps, episode.paths, policy=source.label,
                                 collisions=int(episode.env_metrics["collisions"]))
        inst = env.instance
        metrics = judge_paths(solution["paths"], inst.goals, setting.max_steps)
        judged.append(metrics)
        violations += len(validate_paths(inst.grid, solution["paths"], inst.starts, setting.max_steps))
        env_metrics = episode.env_metrics
        mismatches += int(metrics.success != env_metrics["success"] or not np.isclose(metrics.avg_step,
                                                                                      env_metrics["avg_step"]))
        collisions += int(env_metrics["collisions"])
        agent_steps += int(env_metrics["steps"]) * setting.n_agents
        if keep_solutions:
            solutions.append(solution)
    row: dict[str, Any] = {
        "map": setting.map_name,
        "n_agents": setting.n_agents,
        **aggregate(judged),
        "runtime_s": wall / len(judged),
        "collisions_per_agent_step": collisions / max(agent_steps, 1),
        "shield": source.shield,
        "max_steps": setting.max_steps,
        "wall_s": wall,
        "collisions": collisions,
        "agent_steps": agent_steps,
        "violations": violations,
        "judge_mismatches": mismatches,
        "scen_files": [path.name for path in setting.scen_paths],
        "paper_avg_step": paper_avg_step(setting.map_name, setting.n_agents),
    }
    venv.close()
    if keep_solutions:
        row["solutions"] = solutions
    return row


# ------------------------------------------------------------------ worker processes
_WORKER: dict[str, Any] = {}
_THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")


@contextlib.contextmanager
def single_threaded_children() -> Iterator[None]:
    """Processes started inside the block see one thread for OpenMP, MKL and numba (each worker one core)."""
    saved = {name: os.environ.get(name) for name in _THREAD_VARS}
    os.environ.update(dict.fromkeys(_THREAD_VARS, "1"))
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def init_worker(source: PolicySource) -> None:
    """Pool initializer: one torch thread, the policy loaded once per process."""
    import torch

    torch.set_num_threads(1)
    source.load()
    _WORKER["source"] = source


def run_in_worker(job: tuple[Setting, EnvSettings, int | None, bool, bool]) -> tuple[int, dict[str, Any]]:
    setting, env_settings, seed, deterministic, keep = job
    return setting.index, run_setting(setting, _WORKER["source"], env_settings, seed, deterministic, keep)


def run_settings(settings: Sequence[Setting], source: PolicySource, env_settings: EnvSettings, seed: int | None,
                 deterministic: bool, keep_solutions: bool, workers: int = 1, progress: Any = None) -> list[dict[str, Any]]:
    """Run ``settings`` (in ``workers`` spawned processes when > 1); rows in the order of ``settings``.

    Settings must be distinct (by map and number of agents; ValueError otherwise). ``progress(row)`` is called as
    each setting finishes, in the main process, so that a caller can keep it at once.
    """
    seen: dict[tuple[str, int], int] = {}
    for setting in settings:
        key = (setting.map_name, setting.n_agents)
        if key in seen:
            raise ValueError(f"setting {setting.map_name} with {setting.n_agents} agents is given twice")
        seen[key] = setting.index
    if len({setting.index for setting in settings}) != len(settings):
        raise ValueError("every setting needs its own index")
    jobs = [(setting, env_settings, seed, deterministic, keep_solutions) for setting in settings]
    rows: dict[int, dict[str, Any]] = {}
    if workers <= 1 or len(jobs) <= 1:
        for setting, job in zip(settings, jobs):
            rows[setting.index] = run_setting(setting, source, *job[1:])
            if progress is not None:
                progress(rows[setting.index])
    else:
        import multiprocessing as mp

        # costliest first, so that the last job to start is a short one
        order = sorted(range(len(jobs)), key=lambda k: -settings[k].n_agents * settings[k].max_steps)
        bare = PolicySource(source.spec, source.kind, source.shield)
        with single_threaded_children(), mp.get_context("spawn").Pool(workers, init_worker, (bare,)) as pool:
            for index, row in pool.imap_unordered(run_in_worker, [jobs[k] for k in order]):
                rows[index] = row
                if progress is not None:
                    progress(row)
    return [rows[setting.index] for setting in settings]
