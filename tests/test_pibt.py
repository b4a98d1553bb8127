"""PIBT (sb3_sacha.baselines.pibt): valid joint moves, inheritance and backtracking, priorities, the policy class."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_sacha.baselines import BASELINES, GreedyPolicy, PIBTPolicy, PIBTSwapPolicy, make_baseline, pibt_actions
from sb3_sacha.baselines import pibt as pibt_module
from sb3_sacha.baselines.binding import instance_views
from sb3_sacha.baselines.pibt import PIBTPriorities, initial_priorities, update_priorities
from sb3_sacha.envs import AgentVecEnv, POMAPFEnv, make_random_pomapf, random_grid, sample_instance, shortest_path_distances
from sb3_sacha.envs.config import ACTION_DELTAS, DOWN, LEFT, RIGHT, STAY, UP
from sb3_sacha.envs.engine import GridBatch, make_instance

DELTAS = np.array(ACTION_DELTAS)


def check_joint_step(grid: np.ndarray, positions: np.ndarray, actions: np.ndarray) -> None:
    """No move off the map or into an obstacle, no two agents in one cell, no two agents swapping cells."""
    assert actions.shape == (len(positions),) and actions.dtype == np.int64
    assert ((actions >= 0) & (actions <= STAY)).all()
    targets = positions + DELTAS[actions]
    assert ((targets >= 0) & (targets < grid.shape)).all(), "a move leaves the map"
    assert not grid[targets[:, 0], targets[:, 1]].any(), "a move enters an obstacle"
    cells = [tuple(t) for t in targets.tolist()]
    assert len(set(cells)) == len(cells), "vertex conflict"
    where = {tuple(p): i for i, p in enumerate(positions.tolist())}
    for i, target in enumerate(cells):
        j = where.get(target)
        if j is not None and j != i:
            assert tuple(targets[j]) != tuple(positions[i]), f"agents {i} and {j} swap"


def env_accepts(grid: np.ndarray, positions: np.ndarray, goals: np.ndarray, actions: np.ndarray) -> None:
    """The environment's own engine applies the joint action without cancelling any move."""
    batch = GridBatch(fov_size=3, num_neighbors=1)
    batch.set_instances([make_instance(grid, positions, goals)])
    collided = batch.step(actions)
    assert not collided.any()
    np.testing.assert_array_equal(batch.positions(), positions + DELTAS[actions])


def random_case(seed: int, rows: int, cols: int, density: float, fill: float):
    rng = np.random.default_rng(seed)
    grid = random_grid(rows, cols, density, rng)
    free = int((~grid).sum())
    if free == 0:
        return None
    n = max(1, round(fill * free))
    positions, goals = sample_instance(grid, n, rng)
    return rng, grid, positions, goals, shortest_path_distances(grid, goals)


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), rows=st.integers(1, 7), cols=st.integers(1, 7), density=st.floats(0.0, 0.5),
       fill=st.floats(0.2, 1.0), use_preferences=st.booleans(), random_ties=st.booleans(), swap=st.booleans())
def test_pibt_never_collides_on_crowded_instances(seed, rows, cols, density, fill, use_preferences, random_ties, swap):
    case = random_case(seed, rows, cols, density, fill)
    if case is None:
        return
    rng, grid, positions, goals, distances = case
    n = len(positions)
    priorities = rng.random(n) * 3
    preferences = rng.random((n, 5)) if use_preferences else None
    actions = pibt_actions(grid, distances, positions, priorities, preferences, rng=rng if random_ties else None, swap=swap)
    check_joint_step(grid, positions, actions)
    env_accepts(grid, positions, goals, actions)


@pytest.mark.skipif(pibt_module._plan_kernel is None, reason="numba backend switched off")
@pytest.mark.parametrize("swap", [False, True])
@pytest.mark.parametrize("seed", range(20))
def test_compiled_kernel_matches_python_reference(seed, swap, monkeypatch):
    rng = np.random.default_rng(seed)
    case = random_case(seed, int(rng.integers(2, 9)), int(rng.integers(2, 9)), float(rng.uniform(0, 0.4)), 0.6)
    assert case is not None
    _, grid, positions, _, distances = case
    priorities = rng.random(len(positions))
    compiled = pibt_actions(grid, distances, positions, priorities, swap=swap)
    monkeypatch.setattr(pibt_module, "USE_KERNEL", False)
    np.testing.assert_array_equal(pibt_actions(grid, distances, positions, priorities, swap=swap), compiled)


def test_single_agent_follows_its_shortest_path():
    grid = np.zeros((4, 5), dtype=bool)
    grid[1, 1:4] = True
    goals, position = np.array([[3, 4]]), np.array([[0, 0]])
    distances = shortest_path_distances(grid, goals)
    for _ in range(int(distances[0, 0, 0])):
        action = pibt_actions(grid, distances, position, np.zeros(1))[0]
        nxt = position[0] + DELTAS[action]
        assert distances[0, nxt[0], nxt[1]] == distances[0, position[0, 0], position[0, 1]] - 1
        position = nxt[None]
    assert tuple(position[0]) == (3, 4)
    assert pibt_actions(grid, distances, position, np.zeros(1))[0] == STAY


def test_priority_inheritance_pushes_an_agent_off_its_goal():
    grid = np.zeros((2, 3), dtype=bool)
    goals = np.array([[0, 2], [0, 1]])  # agent 1 stands on its goal, in agent 0's way
    positions = np.array([[0, 0], [0, 1]])
    distances = shortest_path_distances(grid, goals)
    actions = pibt_actions(grid, distances, positions, np.array([1.0, 0.5]))
    assert actions[0] == RIGHT and actions[1] in (RIGHT, DOWN)  # pushed on or aside, never swapping back
    # with the higher priority the agent on its goal stays and the other one waits
    np.testing.assert_array_equal(pibt_actions(grid, distances, positions, np.array([0.5, 1.0])), [STAY, STAY])


def test_backtracking_when_the_pushed_agent_is_stuck():
    grid = np.array([[0, 0, 0], [1, 0, 1]], dtype=bool)
    # agent 1 stands on its goal in the dead end (0, 2): its only way out is agent 0's cell, so it cannot be pushed
    positions, goals = np.array([[0, 1], [0, 2]]), np.array([[0, 2], [0, 2]])
    distances = shortest_path_distances(grid, goals[:1]).repeat(2, axis=0)
    preferences = np.array([[0.0, 0.3, 0.0, 0.6, 0.1], [0.0, 0.0, 0.0, 0.0, 1.0]])  # agent 0: right, then down
    actions = pibt_actions(grid, distances, positions, np.array([1.0, 0.0]), preferences)
    np.testing.assert_array_equal(actions, [DOWN, STAY])  # the push failed, agent 0 took its next candidate
    np.testing.assert_array_equal(pibt_actions(grid, distances, positions, np.array([1.0, 0.0])), [STAY, STAY])


def test_rotation_of_a_cycle_is_allowed():
    grid = np.zeros((2, 2), dtype=bool)
    positions = np.array([[0, 0], [0, 1], [1, 1], [1, 0]])
    goals = np.array([[0, 1], [1, 1], [1, 0], [0, 0]])  # everyone one step clockwise
    distances = shortest_path_distances(grid, goals)
    actions = pibt_actions(grid, distances, positions, np.array([4.0, 3.0, 2.0, 1.0]))
    np.testing.assert_array_equal(actions, [RIGHT, DOWN, LEFT, UP])
    env_accepts(grid, positions, goals, actions)


def test_preferences_order_the_candidates():
    grid = np.zeros((3, 3), dtype=bool)
    positions, goals = np.array([[1, 1]]), np.array([[0, 1]])
    distances = shortest_path_distances(grid, goals)
    assert pibt_actions(grid, distances, positions, np.zeros(1))[0] == UP
    prefs = np.array([[0.1, 0.2, 0.9, 0.3, 0.0]])
    assert pibt_actions(grid, distances, positions, np.zeros(1), prefs)[0] == LEFT
    # equal scores fall back to distance to goal; obstacles never win
    grid[1, 0] = True
    assert pibt_actions(grid, distances, positions, np.zeros(1), np.array([[0.0, 0.0, 1.0, 0.0, 0.0]]))[0] == UP


def test_bad_input_raises():
    grid = np.zeros((2, 2), dtype=bool)
    goals = np.array([[0, 0], [1, 1]])
    distances = shortest_path_distances(grid, goals)
    ok = np.array([[0, 1], [1, 0]])
    with pytest.raises(ValueError, match="share the cell"):
        pibt_actions(grid, distances, np.array([[0, 1], [0, 1]]), np.zeros(2))
    with pytest.raises(ValueError, match="outside"):
        pibt_actions(grid, distances, np.array([[0, 1], [2, 0]]), np.zeros(2))
    grid_obstacle = grid.copy()
    grid_obstacle[1, 0] = True
    with pytest.raises(ValueError, match="obstacle"):
        pibt_actions(grid_obstacle, distances, ok, np.zeros(2))
    with pytest.raises(ValueError, match="distances"):
        pibt_actions(grid, distances[:1], ok, np.zeros(2))
    with pytest.raises(ValueError, match="priorities"):
        pibt_actions(grid, distances, ok, np.array([0.0, np.nan]))
    with pytest.raises(ValueError, match="preferences"):
        pibt_actions(grid, distances, ok, np.zeros(2), np.full((2, 5), np.nan))
    with pytest.raises(ValueError, match="positions"):
        pibt_actions(grid, distances, ok.astype(float), np.zeros(2))


# ---------------------------------------------------------------------------------------------------- priorities
def test_priority_rule():
    base = initial_priorities(np.array([3.0, 0.0, 3.0, 7.0]), np.random.default_rng(0))
    assert ((base >= 0) & (base < 1)).all() and len(set(base.tolist())) == 4
    assert base[3] > max(base[0], base[2]) > min(base[0], base[2]) > base[1]  # farther first, ties random
    by_index = initial_priorities(np.array([2.0, 2.0, 2.0]))
    assert by_index[0] > by_index[1] > by_index[2]
    p = update_priorities(base, base, np.array([False, True, False, False]))
    np.testing.assert_allclose(p, [base[0] + 1, base[1], base[2] + 1, base[3] + 1])
    np.testing.assert_allclose(update_priorities(p, base, np.ones(4, dtype=bool)), base)
    with pytest.raises(ValueError, match="goal_distances"):
        initial_priorities(np.array([1.0, np.inf]))


def test_tracked_priorities_follow_steps_and_episodes():
    env = make_random_pomapf(5, 8, 0.1, max_episode_steps=6, seed=1)
    env.reset()
    policy = PIBTPolicy(env, seed=0)
    tracker = PIBTPriorities()
    views = lambda: list(instance_views(env))  # noqa: E731
    first = tracker(views()[0]).copy()
    np.testing.assert_array_equal(tracker(views()[0]), first)  # the same step: unchanged
    env.step(policy.predict(None)[0])
    second = tracker(views()[0])
    on_goal = views()[0].on_goal
    np.testing.assert_allclose(second, np.where(on_goal, first, first + 1))
    view = views()[0]
    now = view.instance.distances[np.arange(5), view.positions[:, 0], view.positions[:, 1]]
    restarted = tracker(view, episode_start=np.ones(5, dtype=bool))  # fractional parts from where the agents stand
    np.testing.assert_allclose(restarted, initial_priorities(now))
    np.testing.assert_array_equal(tracker(view, episode_start=np.ones(5, dtype=bool)), restarted)  # once per step
    env.reset()
    np.testing.assert_array_less(tracker(views()[0]), 1.0)  # a new episode: fractional parts again


# ---------------------------------------------------------------------------------------------------- solving
def run_episode(env: POMAPFEnv, policy, deterministic: bool = True) -> dict:
    obs, _ = env.reset()
    collisions = 0
    while True:
        actions, _ = policy.predict(obs, deterministic=deterministic)
        obs, _, terminated, truncated, info = env.step(actions)
        collisions += int(info["collisions"].sum())
        if terminated or truncated:
            return {**info["episode_metrics"], "step_collisions": collisions}


@pytest.mark.parametrize(("agents", "density"), [(8, 0.1), (12, 0.15), (16, 0.2)])
def test_pibt_solves_crowded_instances_far_more_often_than_greedy(agents, density):
    seeds = range(30)
    results = {}
    for name in ("greedy", "pibt"):
        wins = 0
        for seed in seeds:
            env = make_random_pomapf(agents, 8, density, max_episode_steps=64, seed=seed)
            metrics = run_episode(env, make_baseline(name, env, seed=seed))
            if name == "pibt":
                assert metrics["step_collisions"] == 0 and metrics["collisions"] == 0
            wins += metrics["success"]
        results[name] = wins / len(seeds)
    # PIBT is incomplete on maps with dead ends (16 agents at density 0.2 fill a third of the free cells), so the
    # bar is relative there; on the less crowded maps it must solve nearly everything
    bar = max(0.5 if agents == 16 else 0.85, results["greedy"] + 0.4)
    assert results["pibt"] >= bar, results


def corridor_env(max_steps: int = 30) -> POMAPFEnv:
    # two rooms joined by a corridor; agent 1 sits on its goal in the corridor, agent 0 must pass it
    grid = np.array([[0, 0, 1, 1, 1, 0, 0],
                     [0, 0, 0, 0, 0, 0, 0],
                     [0, 0, 1, 1, 1, 0, 0]], dtype=bool)
    starts, goals = np.array([[1, 0], [1, 3]]), np.array([[1, 6], [1, 3]])
    return POMAPFEnv(grid, starts, goals, max_episode_steps=max_steps)


@pytest.mark.parametrize("seed", range(5))
def test_corridor_greedy_deadlocks_pibt_succeeds(seed):
    env = corridor_env()
    greedy = run_episode(env, GreedyPolicy(env))
    assert not greedy["success"] and greedy["completion_times"][0] == 30  # waits behind agent 1 forever
    for deterministic in (True, False):
        env = corridor_env()
        metrics = run_episode(env, PIBTPolicy(env, seed=seed), deterministic)
        assert metrics["success"] and metrics["step_collisions"] == 0 and metrics["steps"] <= 20


# a corridor one cell wide from a dead end (column 0) to a junction (column 6)
DEAD_END = np.array([[1, 1, 1, 1, 1, 1, 0, 1],
                     [0, 0, 0, 0, 0, 0, 0, 0],
                     [1, 1, 1, 1, 1, 1, 0, 1]], dtype=bool)


def dead_end_env(max_steps: int = 40) -> POMAPFEnv:
    # the agents start at the two ends and must pass each other
    starts, goals = np.array([[1, 0], [1, 7]]), np.array([[1, 7], [1, 0]])
    return POMAPFEnv(DEAD_END, starts, goals, max_episode_steps=max_steps)


def test_swap_lets_two_agents_pass_in_a_dead_end_corridor_where_plain_pibt_deadlocks():
    plain, swapped = [], []
    for seed in range(12):
        for policy, record in ((PIBTPolicy, plain), (PIBTSwapPolicy, swapped)):
            env = dead_end_env()
            metrics = run_episode(env, policy(env, seed=seed))
            assert metrics["step_collisions"] == 0 and metrics["collisions"] == 0
            record.append(metrics["success"])
    assert all(swapped), swapped
    assert not all(plain), "the layout must be one plain PIBT fails on (the agent pushed into the dead end)"


def test_swap_partner_is_the_agent_ahead_in_the_corridor_only_when_passing_needs_a_swap():
    grid, goals = DEAD_END, np.array([[1, 7], [1, 0]])
    distances = shortest_path_distances(grid, goals)
    # agent 1 (higher priority) would push agent 0 into the dead end: it backs out instead, pulling agent 0
    positions = np.array([[1, 2], [1, 3]])
    actions = pibt_actions(grid, distances, positions, np.array([0.0, 1.0]), swap=True)
    np.testing.assert_array_equal(actions, [RIGHT, RIGHT])
    np.testing.assert_array_equal(pibt_actions(grid, distances, positions, np.array([0.0, 1.0])), [LEFT, LEFT])
    # agent 0 first: it pushes agent 1 out towards the junction, which leaves room to pass: no swap needed
    np.testing.assert_array_equal(pibt_actions(grid, distances, positions, np.array([1.0, 0.0]), swap=True),
                                  pibt_actions(grid, distances, positions, np.array([1.0, 0.0])))


# ---------------------------------------------------------------------------------------------------- policy class
def test_pibt_policy_on_agent_vec_env_never_collides():
    sizes = (3, 9, 6)
    venv = AgentVecEnv([lambda n=n, s=s: make_random_pomapf(n, 6 + s, 0.15, max_episode_steps=12 + s, seed=s)
                        for s, n in enumerate(sizes)])
    policy = PIBTPolicy(venv, seed=0)
    obs = venv.reset()
    episodes = 0
    for step in range(40):
        actions, state = policy.predict(obs)
        assert state is None and actions.shape == (sum(sizes),) and actions.dtype == np.int64
        np.testing.assert_array_equal(policy.predict(obs)[0], actions)  # deterministic: the same state, the same plan
        if step % 2:
            actions, _ = policy.predict(obs, deterministic=False)
        for env, start, n in zip(venv.envs, venv.env_row_starts, sizes):
            check_joint_step(env.instance.grid, env.positions, actions[start:start + n])
        obs, _, dones, infos = venv.step(actions)
        assert not venv.collisions.any()
        episodes += sum(1 for info in infos if "episode_metrics" in info)
        for info in infos:
            if "episode_metrics" in info:
                assert info["episode_metrics"]["collisions"] == 0
    assert episodes > 0


def test_pibt_policy_unwraps_and_rejects():
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import VecMonitor

    venv = VecMonitor(AgentVecEnv([lambda: make_random_pomapf(4, 6, 0.1, max_episode_steps=24, seed=0)]))
    policy = PIBTPolicy(venv, seed=1)
    assert isinstance(policy.env, AgentVecEnv)
    mean_reward, _ = evaluate_policy(policy, venv, n_eval_episodes=2)
    assert np.isfinite(mean_reward)
    with pytest.raises(TypeError, match="POMAPFEnv or an AgentVecEnv"):
        PIBTPolicy(object())


def test_registry():
    assert BASELINES == {"greedy": GreedyPolicy, "pibt": PIBTPolicy, "pibt_swap": PIBTSwapPolicy}
    env = make_random_pomapf(2, 5, 0.0, seed=0)
    assert isinstance(make_baseline("pibt", env, seed=3), PIBTPolicy)
    assert isinstance(make_baseline("greedy", env), GreedyPolicy)
    assert make_baseline("pibt_swap", env).swap and not make_baseline("pibt", env).swap
    with pytest.raises(ValueError, match="unknown baseline 'x'; choose from greedy, pibt, pibt_swap"):
        make_baseline("x", env)
