"""Configuration objects of the partially observable MAPF environment."""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from typing import Any

#: Action indices in the paper's order (Section IV-C): up, down, left, right, stay.
ACTION_NAMES = ("up", "down", "left", "right", "stay")
UP, DOWN, LEFT, RIGHT, STAY = range(5)
#: (d_row, d_col) of each action.
ACTION_DELTAS = ((-1, 0), (1, 0), (0, -1), (0, 1), (0, 0))
N_ACTIONS = len(ACTION_NAMES)

#: Observation variants, named by the normalisation of the heuristic channel (see docs/environment.md).
#: ``"relative_distance"`` is ``"relative"`` with each slot agent's own cell carrying its remaining distance to its goal,
#: squashed into [0, 1). ``"relative_distance_priority"`` (beyond the paper) is ``"relative_distance"`` whose agents
#: channel also tells apart the visible agents that PIBT's priority rule ranks below the observing agent.
HEURISTIC_NORMS = ("relative", "global", "relative_distance", "relative_distance_priority")
#: The normalisations that subtract the slot agent's own value (map-size invariant).
RELATIVE_NORMS = ("relative", "relative_distance", "relative_distance_priority")
#: The variants whose heuristic channel holds each slot agent's squashed remaining distance at its own cell.
OWN_DISTANCE_NORMS = ("relative_distance", "relative_distance_priority")
#: The variants whose agents channel marks priorities: 1 for the observing agent and the visible agents that rank
#: above it by PIBT's rule (:mod:`sb3_sacha.envs.priorities`), :data:`LOWER_PRIORITY_MARK` for those that rank below.
PRIORITY_NORMS = ("relative_distance_priority",)
LOWER_PRIORITY_MARK = 0.5

#: Resolutions of a vertex conflict between moving agents only (see docs/environment.md): ``"lowest_index"`` lets the
#: lowest-index mover into the cell, as the authors' (and DHC's) environment does; ``"cancel_all"`` makes all stay.
VERTEX_CONFLICT_RULES = ("lowest_index", "cancel_all")
DEFAULT_VERTEX_CONFLICTS = "lowest_index"


@dataclass(frozen=True)
class RewardConfig:
    """Individual reward of Table I (from DHC); every field is overridable.

    :param move: reward of a move action that succeeds.
    :param stay_on_goal: reward of staying on the agent's own goal.
    :param stay_off_goal: reward of staying anywhere else.
    :param collision: reward of a move that collides (obstacle, border or agent), in place of ``move``.
    :param goal: reward of every agent, in place of its step reward, on the step where all agents stand on their goals.
    :param arrive: added to an agent's reward on every step on which it steps onto its own goal.
    :param leave: added to an agent's reward on every step on which it steps off its own goal.
    """

    move: float = -0.075
    stay_on_goal: float = 0.0
    stay_off_goal: float = -0.075
    collision: float = -0.5
    goal: float = 3.0
    arrive: float = 0.0
    leave: float = 0.0

    def __post_init__(self) -> None:
        for item in dataclasses.fields(self):
            value = getattr(self, item.name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
                raise ValueError(f"reward {item.name!r} must be a finite number, got {value!r}")
            object.__setattr__(self, item.name, float(value))

    @classmethod
    def from_value(cls, value: RewardConfig | dict[str, Any] | None) -> RewardConfig:
        """Build from ``None`` (defaults), an instance, or a dict of overrides; unknown keys raise ``ValueError``."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, dict):
            known = {field.name for field in dataclasses.fields(cls)}
            unknown = sorted(set(value) - known)
            if unknown:
                raise ValueError(f"Unknown reward key(s) {unknown}; known keys: {sorted(known)}")
            return cls(**value)
        raise TypeError(f"rewards must be a RewardConfig, a dict or None, not {type(value).__name__}")
