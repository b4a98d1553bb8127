"""Curriculum of the paper's Section VI-A: a pool of (agents, map size) tasks that grows as the policy succeeds.

Training starts with one task (2 agents on 10 x 10 maps, obstacle density from the triangular distribution on
[0, 0.5] with mode 0.33). When the success rate of a task over its last ``window`` episodes reaches ``threshold``,
its successors join the pool (``agent_step`` more agents, and a map ``size_step`` cells wider), as long as they stay
within ``max_agents`` / ``max_map_size``; every task of the pool keeps being played.

This module is the curriculum itself, pure Python (no environment, no SB3):

* :class:`Task`, and :class:`Curriculum` — the pool and the promotion rule (pickles to plain data);
* :func:`curriculum_rules` / :func:`check_rules` — the rule's keywords, checked;
* :func:`draw_layout` / :func:`check_pool` — how an epoch splits the agent rows into instances of pool tasks.

What drives it during training lives with its kind:

* :class:`~sb3_sacha.envs.curriculum_vec_env.CurriculumVecEnv` (``sb3_sacha/envs/curriculum_vec_env.py``) — the
  VecEnv whose rows are shared by instances of pool tasks, with a new layout every epoch;
* :class:`~sb3_sacha.common.callbacks.CurriculumCallback` (``sb3_sacha/common/callbacks.py``) — feeds finished
  episodes to the curriculum and widens the env's pool on promotion;
* ``POMAPF-Curriculum-v0`` and :func:`~sb3_sacha.envs.registration.make_curriculum_task_env`
  (``sb3_sacha/envs/registration.py``), registered with the other ids.

Those names stay importable from here (saved models and rl-zoo configs name
``sb3_sacha.common.curriculum.CurriculumCallback``): they are loaded on first access, so importing this module
imports no environment and registers nothing.
"""

from __future__ import annotations

import importlib
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from sb3_sacha.common.validation import check_int_at_least, check_positive_int

if TYPE_CHECKING:
    from sb3_sacha.common.callbacks import CurriculumCallback
    from sb3_sacha.envs.curriculum_vec_env import CurriculumVecEnv
    from sb3_sacha.envs.registration import CURRICULUM_ENV_ID, make_curriculum_task_env
    from sb3_sacha.envs.registration import register_envs as register_curriculum_env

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
    def from_name(cls, name: str) -> Task:
        """The inverse of :attr:`name`: ``"6a_15x15"`` -> ``Task(6, 15)``; ValueError naming a bad name."""
        agents, _, size = name.strip().partition("a_")
        side, _, other = size.partition("x")
        if not (agents.isdigit() and side.isdigit() and other == side):
            raise ValueError(f"a task is written NA_SxS (e.g. 6a_15x15), got {name!r}")
        return cls(int(agents), int(side))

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


def curriculum_rules(threshold: float = 0.9, window: int = 100, agent_step: int = 1, size_step: int = 5,
                     max_agents: int = 72, max_map_size: int = 100, max_agent_density: float = 0.2) -> dict[str, Any]:
    """The promotion rule as the checked keyword dict :class:`Curriculum` takes after its tasks (``ValueError`` if bad)."""
    rules: dict[str, Any] = {
        "threshold": float(threshold), "window": window, "agent_step": agent_step, "size_step": size_step,
        "max_agents": max_agents, "max_map_size": max_map_size, "max_agent_density": float(max_agent_density),
    }
    check_rules(**rules)
    return rules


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
        self.rules = curriculum_rules(threshold, window, agent_step, size_step, max_agents, max_map_size,
                                      max_agent_density)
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


def check_pool(pool: Sequence[Task], num_rows: int) -> None:
    """Raise ``ValueError`` if the pool is empty or one of its tasks needs more agents than ``num_rows``."""
    if not pool:
        raise ValueError("the task pool is empty")
    too_big = [t.name for t in pool if t.num_agents > num_rows]
    if too_big:
        raise ValueError(f"tasks {too_big} need more agents than the {num_rows} rows")


def draw_layout(pool: Sequence[Task], num_rows: int, rng: np.random.Generator) -> list[Task]:
    """Split ``num_rows`` agent rows into instances of tasks drawn uniformly from the pool tasks that still fit.

    Rows left over (fewer than any pool task needs) form one filler instance on the pool's smallest maps.
    """
    check_pool(pool, num_rows)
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


#: names that moved out of this module -> (module, name) they are loaded from on first access
_MOVED = {
    "CURRICULUM_ENV_ID": ("sb3_sacha.envs.registration", "CURRICULUM_ENV_ID"),
    "CurriculumCallback": ("sb3_sacha.common.callbacks", "CurriculumCallback"),
    "CurriculumVecEnv": ("sb3_sacha.envs.curriculum_vec_env", "CurriculumVecEnv"),
    "make_curriculum_task_env": ("sb3_sacha.envs.registration", "make_curriculum_task_env"),
    "register_curriculum_env": ("sb3_sacha.envs.registration", "register_envs"),
}


def __getattr__(name: str) -> Any:
    """The names that moved (:data:`_MOVED`), imported when first asked for."""
    if name not in _MOVED:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    module, attribute = _MOVED[name]
    value = getattr(importlib.import_module(module), attribute)
    globals()[name] = value
    return value


__all__ = ["CURRICULUM_ENV_ID", "Curriculum", "CurriculumCallback", "CurriculumVecEnv", "Task", "check_pool",
           "check_rules", "curriculum_rules", "draw_layout", "make_curriculum_task_env", "register_curriculum_env"]
