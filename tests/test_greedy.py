"""The greedy shortest-path baseline (sb3_sacha.baselines) and the demo."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_sacha.baselines import GreedyPolicy, greedy_actions
from sb3_sacha.envs import AgentVecEnv, make_random_pomapf, random_grid, sample_instance, shortest_path_distances
from sb3_sacha.envs.config import ACTION_DELTAS, STAY

DELTAS = np.array(ACTION_DELTAS)


def reference_actions(grid: np.ndarray, distances: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Per-agent loop version of greedy_actions (deterministic tie breaking)."""
    rows, cols = grid.shape
    occupied = {tuple(p) for p in positions.tolist()}
    out = []
    for i, (r, c) in enumerate(positions.tolist()):
        best, best_value = STAY, distances[i, r, c]
        for action, (dr, dc) in enumerate(ACTION_DELTAS[:STAY]):
            nr, nc = r + dr, c + dc
            if 0 <= nr < rows and 0 <= nc < cols and not grid[nr, nc] and distances[i, nr, nc] < best_value:
                best, best_value = action, distances[i, nr, nc]
        if best != STAY and (r + ACTION_DELTAS[best][0], c + ACTION_DELTAS[best][1]) in occupied:
            best = STAY
        out.append(best)
    claimed: set[tuple[int, int]] = set()
    for i, (r, c) in enumerate(positions.tolist()):  # the first agent into a free cell goes, later ones wait
        if out[i] != STAY:
            target = (r + ACTION_DELTAS[out[i]][0], c + ACTION_DELTAS[out[i]][1])
            if target in claimed:
                out[i] = STAY
            claimed.add(target)
    return np.array(out)


def random_state(rng: np.random.Generator, n: int, size: tuple[int, int], density: float):
    """A random grid, goals and distinct current positions (not starts) of up to ``n`` agents."""
    grid = random_grid(*size, density, rng)
    n = min(n, int((~grid).sum()))
    starts, goals = sample_instance(grid, n, rng)
    free = np.argwhere(~grid)
    positions = free[rng.choice(len(free), size=n, replace=False)]
    return grid, goals, positions, shortest_path_distances(grid, goals)


def walk(grid: np.ndarray, distances: np.ndarray, start: np.ndarray, limit: int) -> int:
    """Steps a single agent takes to its goal following greedy_actions, checking every move goes downhill."""
    position = np.array(start)
    for steps in range(limit + 1):
        action = greedy_actions(grid, distances, position[None])[0]
        if action == STAY:
            return steps
        nxt = position + DELTAS[action]
        assert distances[0, nxt[0], nxt[1]] == distances[0, position[0], position[1]] - 1
        position = nxt
    raise AssertionError("did not stop")


@settings(max_examples=60, deadline=None)
@given(rows=st.integers(1, 12), cols=st.integers(1, 12), data=st.data())
def test_single_agent_on_empty_map_reaches_goal_in_bfs_distance(rows, cols, data):
    cell = st.tuples(st.integers(0, rows - 1), st.integers(0, cols - 1))
    start, goal = np.array(data.draw(cell)), np.array(data.draw(cell))
    grid = np.zeros((rows, cols), dtype=bool)
    distances = shortest_path_distances(grid, goal[None])
    steps = walk(grid, distances, start, rows * cols)
    assert steps == distances[0, start[0], start[1]] == np.abs(start - goal).sum()


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), density=st.floats(0.0, 0.4))
def test_single_agent_follows_a_shortest_path_around_obstacles(seed, density):
    rng = np.random.default_rng(seed)
    grid = random_grid(10, 10, density, rng)
    if (~grid).sum() < 1:
        return
    starts, goals = sample_instance(grid, 1, rng)
    distances = shortest_path_distances(grid, goals)
    assert walk(grid, distances, starts[0], grid.size) == distances[0, starts[0, 0], starts[0, 1]]


def test_on_goal_stays_and_waits_for_occupied_cell():
    grid = np.zeros((1, 4), dtype=bool)
    goals = np.array([[0, 3], [0, 1]])
    positions = np.array([[0, 0], [0, 1]])  # agent 1 stands on its goal, right in agent 0's way
    distances = shortest_path_distances(grid, goals)
    np.testing.assert_array_equal(greedy_actions(grid, distances, positions), [STAY, STAY])
    # with the cell free both want it: the lower index goes, the other waits (no vertex conflict)
    np.testing.assert_array_equal(greedy_actions(grid, distances, np.array([[0, 0], [0, 2]])), [3, STAY])


def test_waits_when_given_occupied_grid_marks_target():
    grid = np.zeros((3, 3), dtype=bool)
    goals, positions = np.array([[0, 1]]), np.array([[2, 1]])
    distances = shortest_path_distances(grid, goals)
    assert greedy_actions(grid, distances, positions)[0] == 0  # up
    occupied = np.zeros_like(grid)
    occupied[1, 1] = True
    assert greedy_actions(grid, distances, positions, occupied=occupied)[0] == STAY


def test_ties_follow_action_order_or_rng():
    grid = np.zeros((3, 3), dtype=bool)
    goals, positions = np.array([[0, 0]]), np.array([[2, 2]])  # up and left both improve
    distances = shortest_path_distances(grid, goals)
    assert greedy_actions(grid, distances, positions)[0] == 0
    rng = np.random.default_rng(0)
    draws = {int(greedy_actions(grid, distances, positions, rng=rng)[0]) for _ in range(50)}
    assert draws == {0, 2}


def check_valid(grid, distances, positions, actions):
    """Every move stays on the map, avoids obstacles and occupied cells and strictly lowers the distance."""
    n = len(positions)
    assert actions.shape == (n,) and np.issubdtype(actions.dtype, np.integer)
    targets = positions + DELTAS[actions]
    assert ((targets >= 0) & (targets < grid.shape)).all()
    assert not grid[targets[:, 0], targets[:, 1]].any()
    moved = np.flatnonzero(actions != STAY)
    occupied = {tuple(p) for p in positions.tolist()}
    assert not any(tuple(t) in occupied for t in targets[moved].tolist())
    here = distances[moved, positions[moved, 0], positions[moved, 1]]
    np.testing.assert_array_equal(distances[moved, targets[moved, 0], targets[moved, 1]], here - 1)


@pytest.mark.parametrize("seed", range(30))
def test_vectorised_matches_reference_and_avoids_obstacles(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 12))
    size = (int(rng.integers(2, 12)), int(rng.integers(2, 12)))
    grid, goals, positions, distances = random_state(rng, n, size, float(rng.uniform(0.0, 0.45)))
    assert len(positions) >= 1
    actions = greedy_actions(grid, distances, positions)
    np.testing.assert_array_equal(actions, reference_actions(grid, distances, positions))
    check_valid(grid, distances, positions, actions)
    check_valid(grid, distances, positions, greedy_actions(grid, distances, positions, rng=rng))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), agents=st.integers(2, 14), size=st.integers(4, 9), density=st.floats(0.0, 0.3))
def test_greedy_never_collides_in_the_environment(seed, agents, size, density):
    env = make_random_pomapf(min(agents, size * size // 3), size, density, max_episode_steps=24, seed=seed)
    policy = GreedyPolicy(env, seed=seed)
    obs, _ = env.reset()
    for step in range(24):
        actions, _ = policy.predict(obs, deterministic=step % 2 == 0)
        obs, _, terminated, truncated, info = env.step(actions)
        assert not info["collisions"].any()
        positions = info["positions"]
        assert len({tuple(p) for p in positions.tolist()}) == len(positions)  # no two agents share a cell
        if terminated or truncated:
            break


def test_greedy_policy_on_pomapf_env():
    env = make_random_pomapf(4, 8, 0.15, max_episode_steps=64, seed=3)
    policy = GreedyPolicy(env)
    obs, _ = env.reset()
    for _ in range(64):
        actions, state = policy.predict(obs)
        assert state is None and actions.shape == (4,) and actions.dtype == np.int64
        assert env.action_space.contains(actions)
        obs, _, terminated, truncated, info = env.step(actions)
        if terminated or truncated:
            break
    assert terminated or truncated
    assert "episode_metrics" in info


def test_greedy_policy_on_agent_vec_env():
    sizes = (3, 5, 2)
    venv = AgentVecEnv([lambda n=n, s=s: make_random_pomapf(n, 7 + s, 0.1, max_episode_steps=20, seed=s)
                        for s, n in enumerate(sizes)])
    policy = GreedyPolicy(venv, seed=0)
    obs = venv.reset()
    for _ in range(30):
        for deterministic in (True, False):
            actions, _ = policy.predict(obs, deterministic=deterministic)
            assert actions.shape == (venv.num_envs,) == (sum(sizes),) and actions.dtype == np.int64
        actions, _ = policy.predict(obs)
        expected = np.concatenate([greedy_actions(e.instance.grid, e.instance.distances, e.positions) for e in venv.envs])
        np.testing.assert_array_equal(actions, expected)
        obs, _, _, _ = venv.step(actions)


def test_greedy_policy_unwraps_and_rejects():
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import VecMonitor

    venv = VecMonitor(AgentVecEnv([lambda: make_random_pomapf(2, 5, 0.0, max_episode_steps=16, seed=0)]))
    policy = GreedyPolicy(venv)
    assert isinstance(policy.env, AgentVecEnv)
    mean_reward, _ = evaluate_policy(policy, venv, n_eval_episodes=2)
    assert np.isfinite(mean_reward)
    with pytest.raises(TypeError, match="POMAPFEnv or an AgentVecEnv"):
        GreedyPolicy(object())


def test_demo_main_writes_png(tmp_path, capsys):
    from PIL import Image

    from sb3_sacha.cli.demo import main

    out = tmp_path / "final.png"
    results = main(["--train", "--policy", "greedy", "--agents", "2", "--size", "6", "--density", "0.1", "--max-steps", "8",
                    "--episodes", "2", "--cell-size", "5", "--out", str(out)])
    assert len(results) == 2 and all("avg_step" in m for m in results)
    with Image.open(out) as image:
        assert image.size == (30, 30)
    text = capsys.readouterr().out
    assert "mean" in text and str(out) in text
