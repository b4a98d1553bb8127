"""benchmarks/stuck_agents.py: the shares of off-goal steps spent waiting and stepping back, read from paths."""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from stuck_agents import off_goal_habits  # noqa: E402


def episode(paths: list[list[tuple[int, int]]], goals: list[tuple[int, int]]) -> SimpleNamespace:
    return SimpleNamespace(paths=np.asarray(paths), instance=SimpleNamespace(goals=np.asarray(goals)))


def test_waits_and_steps_back_are_counted_only_off_goal() -> None:
    # agent 0: waits once, steps right, steps back left (a step back), then reaches its goal and stays there
    # agent 1: on its goal from the start and stays: none of its steps count
    paths = [[(0, 0), (0, 0), (0, 1), (0, 0), (1, 0), (1, 0), (1, 0)],
             [(5, 5)] * 7]
    waits, back = off_goal_habits(episode(paths, [(1, 0), (5, 5)]))
    # agent 0 is off its goal before steps 1-4: one wait (step 1), one step back (step 3) of 4 off-goal steps
    assert waits == pytest.approx(1 / 4)
    assert back == pytest.approx(1 / 4)


def test_an_agent_that_never_moves_while_off_its_goal_waits_every_step() -> None:
    waits, back = off_goal_habits(episode([[(2, 2)] * 5], [(3, 3)]))
    assert (waits, back) == (1.0, 0.0)


def test_a_straight_walk_neither_waits_nor_steps_back() -> None:
    waits, back = off_goal_habits(episode([[(0, c) for c in range(6)]], [(0, 5)]))
    assert (waits, back) == (0.0, 0.0)
