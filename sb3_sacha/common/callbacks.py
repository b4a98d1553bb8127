"""SB3 callbacks for MAPF training: per-episode metrics, resumable checkpoints, a wall-clock time limit, the curriculum."""

from __future__ import annotations

import os
import re
import time
import warnings
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
from stable_baselines3.common.vec_env import unwrap_vec_wrapper

from sb3_sacha.common.atomic import atomic_file
from sb3_sacha.common.curriculum import Curriculum, curriculum_rules
from sb3_sacha.envs.curriculum_vec_env import CurriculumVecEnv

#: logger keys written by :class:`EpisodeMetricsCallback` (under its prefix)
METRIC_KEYS = ("success_rate", "avg_step", "collisions_per_agent_step", "episode_reward", "episodes")
_CHECKPOINT = re.compile(r"(?P<prefix>.+)_(?P<steps>\d+)_steps\.zip")


def finished_episodes(infos: Sequence[dict[str, Any]]) -> list[tuple[int, dict[str, Any]]]:
    """``(first row, episode_metrics)`` of every instance whose episode ended in this step of an AgentVecEnv.

    Every row of a finished instance carries its ``episode_metrics``, its ``instance`` and the VecEnv's
    ``row_layout`` (:class:`~sb3_sacha.envs.layout.RowLayout`), so each instance is reported once, at its first
    row. A row without a ``row_layout`` (another VecEnv's) is an episode of its own.

    :param infos: the step's infos, one per row.
    """
    found = []
    for row, info in enumerate(infos):
        metrics, layout = info.get("episode_metrics"), info.get("row_layout")
        if metrics is not None and (layout is None or layout.starts[info["instance"]] == row):
            found.append((row, metrics))
    return found


class EpisodeMetricsCallback(BaseCallback):
    """Record MAPF episode metrics, one record per finished instance, averaged over the last ``window`` episodes.

    Keys (under ``prefix``): ``success_rate``, ``avg_step`` (the paper's average step per agent),
    ``collisions_per_agent_step``, ``episode_reward`` (mean per-agent return) and ``episodes`` (total count).

    :param window: number of most recent episodes averaged.
    :param prefix: logger namespace.
    """

    def __init__(self, window: int = 100, prefix: str = "mapf", verbose: int = 0) -> None:
        super().__init__(verbose)
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        self.window, self.prefix = window, prefix
        self.buffers: dict[str, deque[float]] = {key: deque(maxlen=window) for key in METRIC_KEYS[:-1]}
        self.episodes = 0

    def _on_step(self) -> bool:
        episodes = finished_episodes(self.locals.get("infos", ()))
        for _, metrics in episodes:
            agent_steps = max(int(metrics["num_agents"]) * int(metrics["steps"]), 1)
            self.buffers["success_rate"].append(float(metrics["success"]))
            self.buffers["avg_step"].append(float(metrics["avg_step"]))
            self.buffers["collisions_per_agent_step"].append(float(metrics["collisions"]) / agent_steps)
            self.buffers["episode_reward"].append(float(np.mean(metrics["returns"])))
        if episodes:
            self.episodes += len(episodes)
            for key, values in self.buffers.items():
                self.logger.record(f"{self.prefix}/{key}", float(np.mean(values)))
            self.logger.record(f"{self.prefix}/episodes", self.episodes)
        return True


class TimeLimitCallback(BaseCallback):
    """Stop ``learn()`` once ``seconds`` of wall-clock time have passed since training started."""

    def __init__(self, seconds: float, verbose: int = 0) -> None:
        super().__init__(verbose)
        if seconds <= 0:
            raise ValueError(f"seconds must be positive, got {seconds}")
        self.seconds = float(seconds)
        self._start = 0.0

    def _on_training_start(self) -> None:
        self._start = time.perf_counter()

    def _on_step(self) -> bool:
        if time.perf_counter() - self._start < self.seconds:
            return True
        if self.verbose:
            print(f"time limit of {self.seconds:.0f} s reached at {self.num_timesteps} timesteps")
        return False


def _write_atomically(path: str, write: Callable[[Any], None]) -> None:
    """``write(file)`` into a temporary file next to ``path``, renamed to ``path`` once complete."""
    with atomic_file(path) as temporary, open(temporary, "wb") as file:
        write(file)


class ResumableCheckpointCallback(CheckpointCallback):
    """SB3's CheckpointCallback (same arguments and file names), written so that a killed run can always resume.

    Each file is written under a temporary name and renamed when complete, the replay buffer before the model: a
    checkpoint zip that exists is complete, and so is its buffer. Only the newest ``keep_buffers`` buffers are kept
    (each one holds the whole buffer: 2.1 GiB at SACHA's default size); 0 keeps all.
    """

    def __init__(self, save_freq: int, save_path: str, name_prefix: str = "rl_model", save_replay_buffer: bool = True,
                 keep_buffers: int = 1, verbose: int = 0) -> None:
        super().__init__(save_freq, save_path, name_prefix, save_replay_buffer, verbose=verbose)
        if keep_buffers < 0:
            raise ValueError(f"keep_buffers must be >= 0, got {keep_buffers}")
        self.keep_buffers = keep_buffers

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq:
            return True
        if self.save_replay_buffer and getattr(self.model, "replay_buffer", None) is not None:
            buffer_path = self._checkpoint_path("replay_buffer_", extension="pkl")
            _write_atomically(buffer_path, self.model.save_replay_buffer)  # type: ignore[attr-defined]
        model_path = self._checkpoint_path(extension="zip")
        _write_atomically(model_path, self.model.save)
        if self.verbose >= 1:
            print(f"Saved checkpoint {model_path}")
        if self.save_replay_buffer and self.keep_buffers:
            self._prune_buffers()
        return True

    def _prune_buffers(self) -> None:
        pattern = re.compile(rf"{re.escape(self.name_prefix)}_replay_buffer_(\d+)_steps\.pkl")
        found = sorted((int(m.group(1)), name) for name in os.listdir(self.save_path) if (m := pattern.fullmatch(name)))
        for _, name in found[: -self.keep_buffers]:
            os.remove(os.path.join(self.save_path, name))


def checkpoint_replay_buffer(model_path: str | Path) -> Path | None:
    """The replay buffer CheckpointCallback saved next to the checkpoint ``<prefix>_<steps>_steps.zip``, if any."""
    path = Path(model_path)
    match = _CHECKPOINT.fullmatch(path.name)
    if match is None:
        return None
    buffer = path.with_name(f"{match['prefix']}_replay_buffer_{match['steps']}_steps.pkl")
    return buffer if buffer.is_file() else None


class CurriculumCallback(BaseCallback):
    """Drive the curriculum of a :class:`~sb3_sacha.envs.curriculum_vec_env.CurriculumVecEnv` training env (Sec. VI-A).

    Counted episodes (``curriculum_counted``) update their task's window; a promotion adds tasks to the env's pool
    (they join at the next epoch). The :class:`~sb3_sacha.common.curriculum.Curriculum` is stored as
    ``model.curriculum``, so every ``model.save`` (checkpoints included) carries the stage, pool and windows; with
    ``restore=True`` a model that holds one continues from it. The task limits are capped at the env's number of rows.

    Logged: ``curriculum/stage``, ``pool_size``, ``max_agents``, ``max_map_size``, ``complete``, ``pool`` (text, for
    tensorboard) and ``curriculum/success/<task>`` (the success rate over each task's window).

    Parameters as :class:`Curriculum`; ``log_tasks`` turns the per-task success scalars off.
    """

    def __init__(self, threshold: float = 0.9, window: int = 100, agent_step: int = 1, size_step: int = 5,
                 max_agents: int = 72, max_map_size: int = 100, max_agent_density: float = 0.2, restore: bool = True,
                 log_tasks: bool = True, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.rules = curriculum_rules(threshold, window, agent_step, size_step, max_agents, max_map_size,
                                      max_agent_density)
        self.restore, self.log_tasks = restore, log_tasks
        self.curriculum: Curriculum | None = None
        self.curriculum_env: CurriculumVecEnv | None = None

    def _init_callback(self) -> None:
        env = unwrap_vec_wrapper(self.training_env, CurriculumVecEnv)
        if env is None:
            name = type(self.training_env).__name__
            raise ValueError(f"CurriculumCallback needs a CurriculumVecEnv training env, got {name}")
        rules = dict(self.rules)
        if rules["max_agents"] > env.num_rows:
            warnings.warn(f"the env has {env.num_rows} rows: the curriculum's tasks are capped at {env.num_rows} agents "
                          f"(max_agents={rules['max_agents']})")
            rules["max_agents"] = env.num_rows
        curriculum = Curriculum(env.pool, **rules)
        saved = getattr(self.model, "curriculum", None) if self.restore else None
        if isinstance(saved, Curriculum):
            curriculum.load_state_dict(saved.state_dict())
            env.set_pool(curriculum.pool, relayout=True)
            if self.verbose:
                print(f"restored curriculum at stage {curriculum.stage} with {len(curriculum.pool)} tasks")
        self.curriculum, self.curriculum_env = curriculum, env
        self.model.curriculum = curriculum  # type: ignore[attr-defined]
        self._record()

    def _on_step(self) -> bool:
        assert self.curriculum is not None and self.curriculum_env is not None
        infos = self.locals.get("infos", ())
        changed = False
        for row, metrics in finished_episodes(infos):
            task = infos[row].get("curriculum_task")
            if task is None or not infos[row].get("curriculum_counted", True):
                continue
            changed = True
            added = self.curriculum.record(task, bool(metrics["success"]))
            if added:
                self.curriculum_env.set_pool(self.curriculum.pool)
                if self.verbose:
                    print(f"curriculum stage {self.curriculum.stage} at {self.num_timesteps} timesteps: {task.name} "
                          f"passed ({self.curriculum.success_rate(task):.2f}); added {', '.join(t.name for t in added)}")
        if changed:
            self._record()
        return True

    def _record(self) -> None:
        curriculum, record = self.curriculum, self.logger.record
        assert curriculum is not None
        record("curriculum/stage", curriculum.stage)
        record("curriculum/pool_size", len(curriculum.pool))
        record("curriculum/max_agents", max(t.num_agents for t in curriculum.pool))
        record("curriculum/max_map_size", max(t.map_size for t in curriculum.pool))
        record("curriculum/complete", int(curriculum.complete))
        record("curriculum/pool", " ".join(t.name for t in curriculum.pool), exclude=("stdout", "log", "json", "csv"))
        if self.log_tasks:
            for task in curriculum.pool:
                rate = curriculum.success_rate(task)
                if rate is not None:
                    record(f"curriculum/success/{task.name}", rate, exclude=("stdout", "log"))


__all__ = [
    "METRIC_KEYS",
    "CurriculumCallback",
    "EpisodeMetricsCallback",
    "ResumableCheckpointCallback",
    "TimeLimitCallback",
    "checkpoint_replay_buffer",
    "finished_episodes",
]
