"""benchmarks/curriculum_ceiling.py: task names, seeded instances shared by every policy, success read from episodes."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
sys.path.insert(0, str(BENCHMARKS))
from curriculum_ceiling import success, task_env  # noqa: E402

from sb3_sacha.common.curriculum import Task  # noqa: E402


@settings(max_examples=30, deadline=None)
@given(agents=st.integers(1, 200), size=st.integers(1, 500))
def test_a_task_name_round_trips(agents: int, size: int) -> None:
    task = Task(agents, size)
    assert Task.from_name(task.name) == task


@pytest.mark.parametrize("name", ["6a_15", "6a_15x16", "a_10x10", "6_15x15", "6a_15x15x15", ""])
def test_a_bad_task_name_is_refused_with_the_name(name: str) -> None:
    with pytest.raises(ValueError, match="NA_SxS"):
        Task.from_name(name)


def test_the_instances_are_the_same_for_every_policy_and_differ_between_instances() -> None:
    first, second = task_env(Task(3, 8), 3, seed=5), task_env(Task(3, 8), 3, seed=5)
    first.reset()
    second.reset()
    grids = [env.instance.grid for env in first.envs]
    assert all(np.array_equal(a.instance.grid, b.instance.grid) for a, b in zip(first.envs, second.envs))
    assert all(np.array_equal(a.instance.goals, b.instance.goals) for a, b in zip(first.envs, second.envs))
    assert not np.array_equal(grids[0], grids[1])


def test_pibt_solves_small_maps_and_a_policy_that_always_stays_solves_nothing() -> None:
    class Stay:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):  # noqa: ANN001, ANN201
            return np.full(len(obs["slot_mask"]), 4), state

    small = Task(2, 8)
    assert success("pibt", small, 4, seed=0, deterministic=True) == pytest.approx(1.0, abs=0.25)
    assert success(Stay(), small, 4, seed=0, deterministic=True) == 0.0


def test_the_command_refuses_a_bad_task_before_loading_anything(tmp_path: Path) -> None:
    missing = tmp_path / "absent.zip"
    result = subprocess.run([sys.executable, str(BENCHMARKS / "curriculum_ceiling.py"), "--model", str(missing),
                             "--tasks", "6a_15"], capture_output=True, text=True, check=False)
    assert result.returncode == 2
    assert "6a_15" in result.stderr and "absent.zip" not in result.stderr
