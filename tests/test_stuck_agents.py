"""benchmarks/stuck_agents.py: the shares of off-goal steps spent waiting and stepping back, read from paths."""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from stuck_agents import against_expert, final_state_scenario, off_goal_habits  # noqa: E402

from sb3_sacha.envs.config import RIGHT, STAY  # noqa: E402
from sb3_sacha.envs.maps import read_scen  # noqa: E402
from sb3_sacha.envs.scenarios import save_scen  # noqa: E402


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


def test_waits_split_into_choices_and_cancelled_moves_and_the_experts_alternatives() -> None:
    # a corridor: agent 0 goes to (0, 3) behind agent 1, which goes to (0, 2)
    distances = np.array([[[3, 2, 1, 0]], [[2, 1, 0, 1]]], dtype=float)
    goals = np.array([(0, 3), (0, 2)])
    # step 0: the expert moves both; the policy keeps agent 0 (by choice) and moves agent 1 onto its goal
    # step 1: agent 0 tries to move and the environment cancels it; agent 1 stays on its goal
    steps = [(np.array([(0, 0), (0, 1)]), np.array([RIGHT, RIGHT]), np.array([STAY, RIGHT])),
             (np.array([(0, 0), (0, 2)]), np.array([RIGHT, STAY]), np.array([RIGHT, STAY]))]
    paths = np.array([[(0, 0), (0, 0), (0, 0)], [(0, 1), (0, 2), (0, 2)]])
    shares = against_expert(steps, paths, goals, distances)
    # three off-goal agent-steps: agent 0 twice, agent 1 once
    assert shares["waits_chosen"] == pytest.approx(1 / 3)
    assert shares["waits_cancelled"] == pytest.approx(1 / 3)
    assert shares["agreement"] == pytest.approx(2 / 3)
    # where the policy stayed, the expert moved agent 0 towards its goal into agent 1's cell: following it
    assert (shares["stay_expert_follows"], shares["stay_expert_stays"], shares["stay_expert_towards_free"],
            shares["stay_expert_away"]) == (1.0, 0.0, 0.0, 0.0)


def test_a_failed_episodes_last_state_is_a_scenario_with_the_jammed_agents_first(tmp_path: Path) -> None:
    # a 1 x 4 corridor: agent 0 ends on its goal (0, 0); agents 1 and 2 end face to face, each on the other's goal
    grid = np.zeros((1, 4), dtype=bool)
    goals = np.array([(0, 0), (0, 3), (0, 2)])
    distances = np.abs(np.arange(4)[None, None, :] - goals[:, 1][:, None, None]).astype(float)
    paths = np.array([[(0, 1), (0, 0)], [(0, 1), (0, 2)], [(0, 3), (0, 3)]])
    finished = SimpleNamespace(paths=paths, instance=SimpleNamespace(goals=goals, grid=grid, distances=distances))
    save_scen(tmp_path / "corridor-final-1.scen", final_state_scenario(finished, "corridor"))
    scen = read_scen(tmp_path / "corridor-final-1.scen")
    assert scen.map_name == "corridor" and (scen.width, scen.height) == (4, 1)
    np.testing.assert_array_equal(scen.starts, [(0, 2), (0, 3), (0, 0)])  # agents 1, 2, then 0
    np.testing.assert_array_equal(scen.goals, [(0, 3), (0, 2), (0, 0)])
    np.testing.assert_array_equal(scen.optimal_lengths, [1, 1, 0])


def test_save_final_onto_a_file_is_refused_before_any_episode(tmp_path: Path) -> None:
    import subprocess

    a_file = tmp_path / "a-file"
    a_file.write_text("x")
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "stuck_agents.py"
    result = subprocess.run([sys.executable, str(script), "--policy", "pibt", "--map", "den312d", "--save-final", str(a_file)],
                            capture_output=True, text=True)
    assert result.returncode == 2
    assert f"--save-final {a_file}: exists and is not a folder" in result.stderr
    assert a_file.read_text() == "x"
