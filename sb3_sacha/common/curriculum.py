"""Curriculum of the paper's Section VI-A: a pool of (agents, map size) tasks that grows as the policy succeeds.

Training starts with one task (2 agents on 10 x 10 maps, obstacle density from the triangular distribution on
[0, 0.5] with mode 0.33). When the success rate of a task over its last ``window`` episodes reaches ``threshold``,
its successors join the pool (``agent_step`` more agents, and a map ``size_step`` cells wider), as long as they stay
within ``max_agents`` / ``max_map_size``; every task of the pool keeps being played.

* :class:`Curriculum` — the pool and the promotion rule (pure Python; pickles to plain data).
* :class:`CurriculumVecEnv` — a VecEnv with a fixed number of agent rows (so the replay buffer and the policy keep
  their shapes) shared by instances of tasks drawn from the pool. An :class:`~sb3_sacha.envs.AgentVecEnv` fixes its
  instances' agent counts, so the layout is redrawn every ``epoch_steps`` steps; the episodes still running then
  are cut as time-limit truncations.
* :class:`CurriculumCallback` — feeds finished episodes to the curriculum, widens the env's pool on promotion, logs
  the stage, pool and per-task success, and stores the curriculum on the model so checkpoints carry it.
"""

from __future__ import annotations

import warnings
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any, cast

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnvWrapper, unwrap_vec_wrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from sb3_sacha.common.callbacks import finished_episodes
from sb3_sacha.common.validation import check_int_at_least, check_positive_int
from sb3_sacha.envs.pomapf import POMAPFEnv
from sb3_sacha.envs.registration import make_random_pomapf
from sb3_sacha.envs.vec_env import AgentVecEnv, row_observation_space

CURRICULUM_ENV_ID = "POMAPF-Curriculum-v0"
TaskLike = Any  # a Task, a (num_agents, map_size) pair or a {"num_agents": .., "map_size": ..} dict


@dataclass(frozen=True, order=True)
class Task:
    """``num_agents`` agents on random ``map_size`` x ``map_size`` maps."""

    num_agents: int
    map_size: int

    def __post_init__(self) -> None:
        for name in ("num_agents", "map_size"):
            object.__setattr__(self, name, check_positive_int(f"Task.{name}", getattr(self, name)))

    @property
    def name(self) -> str:
        return f"{self.num_agents}a_{self.map_size}x{self.map_size}"

    @classmethod
    def parse(cls, value: TaskLike) -> Task:
        if isinstance(value, Task):
            return value
        if isinstance(value, dict) and set(value) == {"num_agents", "map_size"}:
            return cls(value["num_agents"], value["map_size"])
        if isinstance(value, (list, tuple)) and len(value) == 2:
            return cls(*value)
        raise ValueError(f"a task is (num_agents, map_size) or {{num_agents: .., map_size: ..}}, got {value!r}")


def check_rules(threshold: float, window: int, agent_step: int, size_step: int, max_agents: int, max_map_size: int,
                max_agent_density: float) -> None:
    """Raise ``ValueError`` for a bad promotion rule."""
    if not 0.0 <= threshold <= 1.0:
        raise ValueError(f"threshold must lie in [0, 1], got {threshold}")
    for name, value, low in (("window", window, 1), ("agent_step", agent_step, 0), ("size_step", size_step, 0),
                             ("max_agents", max_agents, 1), ("max_map_size", max_map_size, 1)):
        check_int_at_least(name, value, low)
    if agent_step == 0 and size_step == 0:
        raise ValueError("agent_step and size_step are both 0: the curriculum could never grow")
    if not 0.0 < max_agent_density <= 1.0:
        raise ValueError(f"max_agent_density must lie in (0, 1], got {max_agent_density}")


class Curriculum:
    """The task pool and its promotion rule.

    :param tasks: the initial pool (paper: 2 agents on 10 x 10 maps).
    :param threshold: success rate over the last ``window`` episodes of a task that promotes it.
    :param window: number of episodes of a task its success rate is taken over (and needed before promotion).
    :param agent_step: a promoted task adds the task with this many more agents (0: never).
    :param size_step: ... and the task on maps this much wider (0: never).
    :param max_agents: no task with more agents joins the pool (paper: 72).
    :param max_map_size: no task on wider maps joins the pool (paper: 100).
    :param max_agent_density: no task with more agents than this fraction of its map's cells joins the pool.
    """

    def __init__(self, tasks: Iterable[TaskLike] = ((2, 10),), threshold: float = 0.9, window: int = 100,
                 agent_step: int = 1, size_step: int = 5, max_agents: int = 72, max_map_size: int = 100,
                 max_agent_density: float = 0.2) -> None:
        self.rules: dict[str, Any] = {
            "threshold": float(threshold), "window": window, "agent_step": agent_step, "size_step": size_step,
            "max_agents": max_agents, "max_map_size": max_map_size, "max_agent_density": float(max_agent_density),
        }
        check_rules(**self.rules)
        self.threshold, self.window = float(threshold), int(window)
        self.pool: list[Task] = []
        self.promoted: set[Task] = set()
        self.windows: dict[Task, deque[bool]] = {}
        self.episodes: dict[Task, int] = {}
        for value in tasks:
            task = Task.parse(value)
            if not self.admissible(task):
                raise ValueError(f"initial task {task.name} exceeds the limits {self.rules}")
            self._add(task)
        if not self.pool:
            raise ValueError("the curriculum needs at least one initial task")

    def _add(self, task: Task) -> None:
        if task not in self.windows:
            self.pool.append(task)
            self.windows[task] = deque(maxlen=self.window)
            self.episodes[task] = 0

    # ------------------------------------------------------------------ rule
    def admissible(self, task: Task) -> bool:
        rules = self.rules
        return (task.num_agents <= rules["max_agents"] and task.map_size <= rules["max_map_size"]
                and task.num_agents <= rules["max_agent_density"] * task.map_size**2)

    def successors(self, task: Task) -> list[Task]:
        """The admissible tasks a promotion of ``task`` adds: more agents, a larger map."""
        steps = [(self.rules["agent_step"], 0), (0, self.rules["size_step"])]
        candidates = [Task(task.num_agents + da, task.map_size + ds) for da, ds in steps if da or ds]
        return [t for t in candidates if self.admissible(t)]

    def success_rate(self, task: Task) -> float | None:
        window = self.windows.get(task)
        return float(np.mean(window)) if window else None

    def record(self, task: Task, success: bool) -> list[Task]:
        """Count one finished episode of ``task``; return the tasks it added to the pool (on promotion)."""
        window = self.windows.get(task)
        if window is None:  # not a pool task (e.g. a filler instance)
            return []
        window.append(bool(success))
        self.episodes[task] += 1
        if task in self.promoted or len(window) < self.window or np.mean(window) < self.threshold:
            return []
        self.promoted.add(task)
        added = [t for t in self.successors(task) if t not in self.windows]
        for new in added:
            self._add(new)
        return added

    @property
    def stage(self) -> int:
        """Number of promotions so far."""
        return len(self.promoted)

    @property
    def complete(self) -> bool:
        """True once no further task can join the pool."""
        return all(s in self.windows for t in self.pool for s in self.successors(t))

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict[str, Any]:
        """Pool, promotions and windows as plain JSON-able data."""
        return {"tasks": [{"num_agents": t.num_agents, "map_size": t.map_size, "promoted": t in self.promoted,
                           "episodes": self.episodes[t], "window": [int(s) for s in self.windows[t]]} for t in self.pool]}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Replace the pool, promotions and windows by those of ``state`` (the rules stay this object's)."""
        entries = state.get("tasks") if isinstance(state, dict) else None
        if not entries:
            raise ValueError("a curriculum state needs a non-empty 'tasks' list")
        self.pool, self.promoted, self.windows, self.episodes = [], set(), {}, {}
        for entry in entries:
            task = Task(entry["num_agents"], entry["map_size"])
            self._add(task)
            self.windows[task].extend(bool(s) for s in entry.get("window", ()))
            self.episodes[task] = int(entry.get("episodes", 0))
            if entry.get("promoted", False):
                self.promoted.add(task)

    def __getstate__(self) -> dict[str, Any]:
        return {"rules": self.rules, "state": self.state_dict()}

    def __setstate__(self, data: dict[str, Any]) -> None:
        first = data["state"]["tasks"][0]
        self.__init__([(first["num_agents"], first["map_size"])], **data["rules"])  # type: ignore[misc]
        self.load_state_dict(data["state"])

    def __repr__(self) -> str:
        return f"Curriculum(stage={self.stage}, pool=[{', '.join(t.name for t in self.pool)}])"


def draw_layout(pool: Sequence[Task], num_rows: int, rng: np.random.Generator) -> list[Task]:
    """Split ``num_rows`` agent rows into instances of tasks drawn uniformly from the pool tasks that still fit.

    Rows left over (fewer than any pool task needs) form one filler instance on the pool's smallest maps.
    """
    if not pool:
        raise ValueError("the task pool is empty")
    too_big = [t.name for t in pool if t.num_agents > num_rows]
    if too_big:
        raise ValueError(f"tasks {too_big} need more agents than the {num_rows} rows")
    layout, remaining = [], num_rows
    while remaining:
        fitting = [t for t in pool if t.num_agents <= remaining]
        if not fitting:
            layout.append(Task(remaining, min(t.map_size for t in pool)))
            break
        task = fitting[int(rng.integers(len(fitting)))]
        layout.append(task)
        remaining -= task.num_agents
    return layout


class CurriculumVecEnv(VecEnvWrapper):
    """``num_rows`` agent rows shared by instances of tasks drawn from a pool; a new layout every epoch.

    Each epoch (``epoch_steps`` vector steps, default 4 x ``max_episode_steps``) splits the rows into instances
    of pool tasks (:func:`draw_layout`) and plays them in an :class:`~sb3_sacha.envs.AgentVecEnv`; every reset
    of an instance draws a new random map and instance of its task. At the end of an epoch the episodes still
    running are cut: their rows are done with ``TimeLimit.truncated`` (and ``curriculum_cut``), so SB3 and SACHA
    bootstrap them like time limits, and the next observation comes from the new layout.

    Rows of a finished instance carry ``curriculum_task`` (a :class:`Task`) and ``curriculum_counted``: whether
    the episode started at least ``max_episode_steps`` before the epoch's end — such episodes always finish
    before the cut, so counting only them keeps the success statistics free of the cut's bias towards short
    (successful) episodes.

    The observation space is the AgentVecEnv's for ``num_rows`` agents, whatever the layout.

    :param num_rows: number of agent rows (the VecEnv's ``num_envs``); bounds the agents of any task.
    :param num_agents: agents of the initial task (paper: 2).
    :param map_size: map side of the initial task (paper: 10).
    :param density: obstacle density; ``None`` draws it from the training distribution at every reset.
    :param epoch_steps: vector steps between layouts (must exceed ``max_episode_steps``).
    :param tasks: the initial pool instead of ``(num_agents, map_size)``.
    :param seed: seed of the layouts and instances.
    :param env_kwargs: :class:`~sb3_sacha.envs.POMAPFEnv` keywords (``max_episode_steps``, ``fov_size``, ...).
    """

    def __init__(self, num_rows: int = 64, num_agents: int = 2, map_size: int = 10, density: float | None = None,
                 epoch_steps: int | None = None, tasks: Iterable[TaskLike] | None = None, seed: int | None = None,
                 **env_kwargs: Any) -> None:
        self.num_rows, self.density, self.env_kwargs = check_positive_int("num_rows", num_rows), density, dict(env_kwargs)
        self._rng = np.random.default_rng(seed)
        self._pool: list[Task] = []
        self._relayout = False
        self.set_pool([Task(num_agents, map_size)] if tasks is None else [Task.parse(t) for t in tasks])
        venv = self._build(draw_layout(self._pool, self.num_rows, self._rng))
        probe = cast(POMAPFEnv, venv.envs[0])
        self.max_episode_steps = int(probe.max_episode_steps)
        self.epoch_steps = 4 * self.max_episode_steps if epoch_steps is None else int(epoch_steps)
        if self.epoch_steps <= self.max_episode_steps:
            raise ValueError(f"epoch_steps ({self.epoch_steps}) must exceed max_episode_steps ({self.max_episode_steps})")
        space = row_observation_space(probe.num_neighbors, probe.fov_size, self.num_rows, self.num_rows)
        super().__init__(venv, observation_space=space, action_space=venv.action_space)
        self.venv: AgentVecEnv
        self.epoch, self._epoch_step, self._relayout = 0, 0, False
        self._episode_start = np.zeros(venv.num_instances, dtype=np.int64)

    # ------------------------------------------------------------------ pool and layout
    @property
    def pool(self) -> tuple[Task, ...]:
        return tuple(self._pool)

    def set_pool(self, tasks: Iterable[TaskLike], relayout: bool = False) -> None:
        """Draw the next layouts from ``tasks``; ``relayout=True`` cuts the current epoch at the next step."""
        pool = list(dict.fromkeys(Task.parse(t) for t in tasks))
        if not pool:
            raise ValueError("the task pool is empty")
        too_big = [t.name for t in pool if t.num_agents > self.num_rows]
        if too_big:
            raise ValueError(f"tasks {too_big} need more agents than the {self.num_rows} rows")
        self._pool = pool
        self._relayout = self._relayout or relayout

    def _build(self, layout: list[Task]) -> AgentVecEnv:
        fns = [partial(make_random_pomapf, t.num_agents, t.map_size, self.density, **self.env_kwargs) for t in layout]
        try:
            venv = AgentVecEnv(fns)
        except TypeError as error:
            raise ValueError(f"bad environment keyword in {sorted(self.env_kwargs)}: {error}") from error
        self.tasks = layout
        self._row_instance = venv.agent_instance
        return venv

    def _start_epoch(self) -> VecEnvObs:
        self.venv.close()
        self.venv = self._build(draw_layout(self._pool, self.num_rows, self._rng))
        self.venv.seed(int(self._rng.integers(2**31 - 1)))
        self.epoch, self._epoch_step, self._relayout = self.epoch + 1, 0, False
        self._episode_start = np.zeros(len(self.tasks), dtype=np.int64)
        return self.venv.reset()

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> VecEnvObs:
        """Start a new epoch: a fresh layout drawn from the pool."""
        return self._start_epoch()

    def seed(self, seed: int | None = None) -> list[int | None]:
        self._rng = np.random.default_rng(seed)
        return [None if seed is None else seed + row for row in range(self.num_envs)]

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        self._epoch_step += 1
        if dones.any():
            self._annotate(dones, infos)
        if self._epoch_step >= self.epoch_steps or self._relayout:
            obs = self._cut(obs, dones, infos)
        return obs, rewards, dones, infos

    def _annotate(self, dones: np.ndarray, infos: list[dict[str, Any]]) -> None:
        starts = self.venv.env_row_starts
        for b in np.unique(self._row_instance[dones]):
            task = self.tasks[b]
            counted = bool(self._episode_start[b] + self.max_episode_steps <= self.epoch_steps)
            for row in range(int(starts[b]), int(starts[b]) + task.num_agents):
                infos[row]["curriculum_task"] = task
                infos[row]["curriculum_counted"] = counted
            self._episode_start[b] = self._epoch_step

    def _cut(self, obs: Any, dones: np.ndarray, infos: list[dict[str, Any]]) -> VecEnvObs:
        for row in np.flatnonzero(~dones):
            info = infos[row]
            info["terminal_observation"] = {key: value[row].copy() for key, value in obs.items()}
            info["TimeLimit.truncated"] = True
            info["curriculum_cut"] = True
        dones[:] = True
        return self._start_epoch()


class CurriculumCallback(BaseCallback):
    """Drive the curriculum of a :class:`CurriculumVecEnv` training env (paper Section VI-A).

    Counted episodes (``curriculum_counted``) update their task's window; a promotion adds tasks to the env's pool
    (they join at the next epoch). The :class:`Curriculum` is stored as ``model.curriculum``, so every
    ``model.save`` (checkpoints included) carries the stage, pool and windows; with ``restore=True`` a model that
    holds one continues from it. The task limits are capped at the env's number of rows.

    Logged: ``curriculum/stage``, ``pool_size``, ``max_agents``, ``max_map_size``, ``complete``, ``pool`` (text, for
    tensorboard) and ``curriculum/success/<task>`` (the success rate over each task's window).

    Parameters as :class:`Curriculum`; ``log_tasks`` turns the per-task success scalars off.
    """

    def __init__(self, threshold: float = 0.9, window: int = 100, agent_step: int = 1, size_step: int = 5,
                 max_agents: int = 72, max_map_size: int = 100, max_agent_density: float = 0.2, restore: bool = True,
                 log_tasks: bool = True, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.rules: dict[str, Any] = {"threshold": threshold, "window": window, "agent_step": agent_step,
                                      "size_step": size_step, "max_agents": max_agents, "max_map_size": max_map_size,
                                      "max_agent_density": max_agent_density}
        check_rules(**self.rules)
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


# ---------------------------------------------------------------------- gymnasium id
def make_curriculum_task_env(num_rows: int = 64, num_agents: int = 2, map_size: int = 10, density: float | None = None,
                             epoch_steps: int | None = None, tasks: Iterable[TaskLike] | None = None,
                             **kwargs: Any) -> POMAPFEnv:
    """``gymnasium.make`` entry point of ``POMAPF-Curriculum-v0``: one instance of the first task.

    The curriculum itself needs many instances: :class:`CurriculumVecEnv` takes the same keywords.
    """
    del num_rows, epoch_steps
    first = Task(num_agents, map_size) if tasks is None else Task.parse(next(iter(tasks)))
    return make_random_pomapf(first.num_agents, first.map_size, density, **kwargs)


def register_curriculum_env() -> None:
    """Register ``POMAPF-Curriculum-v0`` (idempotent)."""
    if CURRICULUM_ENV_ID not in gym.registry:
        gym.register(id=CURRICULUM_ENV_ID, entry_point="sb3_sacha.common.curriculum:make_curriculum_task_env",
                     disable_env_checker=True, order_enforce=False)


register_curriculum_env()

__all__ = ["CURRICULUM_ENV_ID", "Curriculum", "CurriculumCallback", "CurriculumVecEnv", "Task", "check_rules",
           "draw_layout", "make_curriculum_task_env", "register_curriculum_env"]
