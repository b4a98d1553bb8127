"""The CS-PIBT collision shield (sb3_sacha.baselines.shield): colliding preferences become valid joint steps."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_pibt import check_joint_step, dead_end_env, env_accepts, random_case

from sb3_sacha import SACHA
from sb3_sacha.baselines import GreedyPolicy, PIBTPolicy, ShieldedPolicy, greedy_actions, shield_actions
from sb3_sacha.baselines.pibt import usable_actions
from sb3_sacha.baselines.shield import leading_agents, sacha_action_probabilities
from sb3_sacha.envs import AgentVecEnv, POMAPFEnv, make_pomapf, make_random_pomapf, shortest_path_distances
from sb3_sacha.envs.config import ACTION_DELTAS, DOWN, LEFT, RIGHT, STAY, UP

DELTAS = np.array(ACTION_DELTAS)
SMALL = {"features_dim": 32, "channels": 8, "num_heads": 2}


def probs_for(*rows: dict[int, float]) -> np.ndarray:
    """(n, 5) probabilities: the given actions' weights, the rest sharing what is left equally."""
    out = np.zeros((len(rows), 5))
    for i, row in enumerate(rows):
        rest = [a for a in range(5) if a not in row]
        out[i, list(row)] = list(row.values())
        out[i, rest] = (1.0 - sum(row.values())) / len(rest)
    return out


def open_grid(rows: int = 3, cols: int = 3):
    return np.zeros((rows, cols), dtype=bool)


def test_two_agents_wanting_the_same_cell():
    grid = open_grid()
    positions, goals = np.array([[1, 0], [1, 2]]), np.array([[1, 2], [1, 0]])
    distances = shortest_path_distances(grid, goals)
    probs = probs_for({RIGHT: 0.8, STAY: 0.1}, {LEFT: 0.7, STAY: 0.2})
    actions = shield_actions(grid, distances, positions, probs, np.array([2.0, 1.0]))
    assert actions[0] == RIGHT and actions[1] == STAY  # the higher priority wins, the other takes its next choice
    check_joint_step(grid, positions, actions)
    actions = shield_actions(grid, distances, positions, probs, np.array([1.0, 2.0]))
    assert actions[1] == LEFT and actions[0] == STAY


def test_two_agents_wanting_to_swap():
    grid = open_grid()
    positions, goals = np.array([[1, 0], [1, 1]]), np.array([[1, 1], [1, 0]])
    distances = shortest_path_distances(grid, goals)
    probs = probs_for({RIGHT: 0.9, UP: 0.05}, {LEFT: 0.9, UP: 0.06, DOWN: 0.03})
    actions = shield_actions(grid, distances, positions, probs, np.array([2.0, 1.0]))
    # agent 0 keeps its move; agent 1 is pushed out of the cell and cannot swap back, so it takes up
    np.testing.assert_array_equal(actions, [RIGHT, UP])
    env_accepts(grid, positions, goals, actions)


def test_agent_preferring_an_obstacle_or_the_border():
    grid = open_grid()
    grid[0, 1] = True
    positions, goals = np.array([[1, 1], [2, 2]]), np.array([[1, 2], [2, 0]])
    distances = shortest_path_distances(grid, goals)
    probs = probs_for({UP: 0.9, LEFT: 0.06}, {DOWN: 0.6, RIGHT: 0.3, LEFT: 0.05})
    actions = shield_actions(grid, distances, positions, probs, np.zeros(2))
    np.testing.assert_array_equal(actions, [LEFT, LEFT])
    check_joint_step(grid, positions, actions)


def test_sampled_first_choice_follows_the_distribution_over_usable_actions():
    grid = open_grid(1, 3)
    positions, goals = np.array([[0, 1]]), np.array([[0, 2]])
    distances = shortest_path_distances(grid, goals)
    probs = np.array([[0.5, 0.0, 0.3, 0.1, 0.1]])  # up leaves the map: never drawn
    rng = np.random.default_rng(0)
    draws = np.array([shield_actions(grid, distances, positions, probs, np.zeros(1), rng, sample=True)[0]
                      for _ in range(600)])
    assert set(draws.tolist()) == {LEFT, RIGHT, STAY}
    np.testing.assert_allclose(np.mean(draws == LEFT), 0.6, atol=0.07)
    with pytest.raises(ValueError, match="needs an rng"):
        shield_actions(grid, distances, positions, probs, np.zeros(1), sample=True)


def test_bad_probabilities_raise():
    grid = open_grid()
    positions, goals = np.array([[0, 0]]), np.array([[2, 2]])
    distances = shortest_path_distances(grid, goals)
    with pytest.raises(ValueError, match=r"shape \(1, 5\)"):
        shield_actions(grid, distances, positions, np.ones((1, 4)), np.zeros(1))
    with pytest.raises(ValueError, match="non-negative"):
        shield_actions(grid, distances, positions, -np.ones((1, 5)), np.zeros(1))


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), rows=st.integers(1, 7), cols=st.integers(1, 7), density=st.floats(0.0, 0.5),
       fill=st.floats(0.2, 1.0), sample=st.booleans(), peaked=st.booleans(), swap=st.booleans())
def test_random_preferences_never_collide(seed, rows, cols, density, fill, sample, peaked, swap):
    case = random_case(seed, rows, cols, density, fill)
    if case is None:
        return
    rng, grid, positions, goals, distances = case
    n = len(positions)
    probs = rng.dirichlet(np.full(5, 0.2 if peaked else 1.0), size=n)
    actions = shield_actions(grid, distances, positions, probs, rng.random(n), rng, sample=sample, swap=swap)
    check_joint_step(grid, positions, actions)
    env_accepts(grid, positions, goals, actions)


def joint_step_is_valid(grid: np.ndarray, positions: np.ndarray, actions: np.ndarray) -> bool:
    try:
        check_joint_step(grid, positions, actions)
    except AssertionError:
        return False
    return True


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), fill=st.floats(0.05, 0.5))
def test_a_collision_free_choice_is_kept(seed, fill):
    case = random_case(seed, 6, 6, 0.2, fill)
    rng, grid, positions, goals, distances = case
    n = len(positions)
    probs = rng.dirichlet(np.ones(5), size=n)
    probs[~usable_actions(grid, positions)] = 0.0
    choice = probs.argmax(axis=1)
    if joint_step_is_valid(grid, positions, choice):
        np.testing.assert_array_equal(shield_actions(grid, distances, positions, probs, rng.random(n)), choice)


# ---------------------------------------------------------------------------------------------------- policies
def small_venv(instances: int = 2, agents: int = 5, steps: int = 12, seed: int = 0) -> AgentVecEnv:
    venv = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=agents, map_size=6, density=0.15,
                                            max_episode_steps=steps) for _ in range(instances)])
    venv.seed(seed)
    return venv


def test_shielded_sacha_never_collides_and_carries_the_memory():
    venv = small_venv()
    model = SACHA("AttnPolicy", venv, policy_kwargs={"features_extractor_kwargs": SMALL}, buffer_size=100, seed=0)
    shielded = ShieldedPolicy(model, venv, seed=0)
    obs = venv.reset()
    state, episode_start = None, np.ones(venv.num_envs, dtype=bool)
    finished = 0
    for step in range(14):  # past the 12-step limit: the instances reset on the way
        actions, next_state = shielded.predict(obs, state, episode_start, deterministic=step % 2 == 0)
        _, expected_state = model.predict(obs, state, episode_start, deterministic=True)
        assert next_state.shape == (venv.num_envs, model.policy.hidden_size)
        np.testing.assert_allclose(next_state, expected_state, rtol=1e-5, atol=1e-6)  # the same memory as SACHA.predict
        obs, _, dones, infos = venv.step(actions)
        assert not venv.collisions.any()
        finished += sum("episode_metrics" in info for info in infos)
        state, episode_start = next_state, dones
    assert finished == venv.num_envs


def test_sacha_probabilities_match_predict():
    venv = small_venv(1, 3)
    model = SACHA("AttnPolicy", venv, policy_kwargs={"features_extractor_kwargs": SMALL}, buffer_size=100, seed=1)
    obs = venv.reset()
    probs, state = sacha_action_probabilities(model.policy, obs)
    np.testing.assert_allclose(probs.sum(axis=1), 1.0, rtol=1e-6)
    actions, expected = model.predict(obs, None, None, deterministic=True)
    np.testing.assert_array_equal(probs.argmax(axis=1), actions)
    np.testing.assert_allclose(state, expected, rtol=1e-5, atol=1e-6)


class Downhill:
    """Every agent steps downhill on its distance map, blind to the other agents (the shield must sort it out)."""

    def __init__(self, env: POMAPFEnv) -> None:
        self.env = env

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        inst = self.env.instance
        return greedy_actions(inst.grid, inst.distances, self.env.positions, occupied=np.zeros_like(inst.grid)), state


def run(env: POMAPFEnv, policy) -> tuple[bool, int]:
    obs, _ = env.reset()
    collisions = 0
    while True:
        actions, state = policy.predict(obs)
        assert state is None
        obs, _, terminated, truncated, info = env.step(actions)
        collisions += int(info["collisions"].sum())
        if terminated or truncated:
            return info["episode_metrics"]["success"], collisions


def test_shielded_scripted_policies_never_collide_and_the_shield_unblocks_them():
    wins = {"greedy": 0, "downhill": 0, "shielded downhill": 0}
    for seed in range(12):
        env = make_random_pomapf(8, 8, 0.1, max_episode_steps=48, seed=seed)
        assert run(env, ShieldedPolicy(GreedyPolicy(env), env, seed=seed))[1] == 0
        env = make_random_pomapf(8, 8, 0.1, max_episode_steps=48, seed=seed)
        wins["greedy"] += run(env, GreedyPolicy(env))[0]
        env = make_random_pomapf(8, 8, 0.1, max_episode_steps=48, seed=seed)
        wins["downhill"] += run(env, Downhill(env))[0]
        env = make_random_pomapf(8, 8, 0.1, max_episode_steps=48, seed=seed)
        success, collisions = run(env, ShieldedPolicy(Downhill(env), env, seed=seed))
        wins["shielded downhill"] += success
        assert collisions == 0
    # the one-hot choices of a blind policy, ordered by distance behind the first: about PIBT
    assert wins["shielded downhill"] >= max(wins["greedy"], wins["downhill"]) + 6, wins


def test_swap_shield_lets_a_blind_policy_pass_in_a_dead_end_corridor():
    """Shielded by plain CS-PIBT, two agents of a distance-following policy deadlock in a one-cell corridor with a
    dead end; planned with the swap operation (the ``pibt_swap`` shield) they always pass each other."""
    plain, swapped = [], []
    for seed in range(12):
        for swap, record in ((False, plain), (True, swapped)):
            env = dead_end_env()
            success, collisions = run(env, ShieldedPolicy(Downhill(env), env, seed=seed, swap=swap))
            assert collisions == 0
            record.append(success)
    assert all(swapped), swapped
    assert not all(plain), "the layout must be one the plain shield fails on"


def test_named_shields_build_their_planner_and_an_unknown_name_is_refused():
    from sb3_sacha.evaluation.policies import SHIELDS, shielded
    from sb3_sacha.evaluation.rollouts import bind_policy

    env = dead_end_env()
    assert SHIELDS == ("pibt", "pibt_swap", "pibt_patient", "pibt_swap_patient", "pibt_eager", "pibt_swap_patient_eager",
                       "pibt_led", "pibt_swap_patient_eager_led", "pibt_led4", "pibt_led4_half")
    built = {name: shielded(Downhill(env), env, name) for name in SHIELDS}
    settings_of = {name: (policy.swap, policy.patience, policy.eager, policy.leaders, policy.leader_share)
                   for name, policy in built.items()}
    assert settings_of == {
        "pibt": (False, None, False, 0, None), "pibt_swap": (True, None, False, 0, None),
        "pibt_patient": (False, 1, False, 0, None), "pibt_swap_patient": (True, 1, False, 0, None),
        "pibt_eager": (False, None, True, 0, None), "pibt_swap_patient_eager": (True, 1, True, 0, None),
        "pibt_led": (False, None, False, 1, None), "pibt_swap_patient_eager_led": (True, 1, True, 1, None),
        "pibt_led4": (False, None, False, 4, None), "pibt_led4_half": (False, None, False, 4, 0.5)}
    with pytest.raises(ValueError, match="unknown shield 'cbs'"):
        bind_policy(Downhill(env), env, shield="cbs")
    with pytest.raises(ValueError, match="unknown shield"):
        bind_policy("pibt", env, shield="cbs")


class FixedProbabilities:
    """A model exposing action_probabilities: everybody wants to go up; its state counts the calls."""

    def action_probabilities(self, observation, state=None, episode_start=None):
        n = len(observation["fov"])
        return np.tile([0.9, 0.0, 0.0, 0.0, 0.1], (n, 1)), (0 if state is None else state) + 1


def test_model_with_action_probabilities_and_pibt_one_hot():
    grid = np.zeros((3, 1), dtype=bool)
    env = POMAPFEnv(grid, np.array([[1, 0], [2, 0]]), np.array([[0, 0], [1, 0]]), max_episode_steps=4)
    obs, _ = env.reset()
    shielded = ShieldedPolicy(FixedProbabilities(), env)
    actions, state = shielded.predict(obs, None)
    np.testing.assert_array_equal(actions, [UP, UP])  # the agent behind follows
    assert shielded.predict(obs, state)[1] == 2
    np.testing.assert_array_equal(ShieldedPolicy(PIBTPolicy(env), env).predict(obs)[0], [UP, UP])
    with pytest.raises(TypeError, match="predict"):
        ShieldedPolicy(object(), env)
    with pytest.raises(TypeError, match="POMAPFEnv or an AgentVecEnv"):
        ShieldedPolicy(FixedProbabilities(), object())


class AlwaysStay:
    """A policy that never moves: every agent's whole probability on stay."""

    def action_probabilities(self, observation, state=None, episode_start=None):
        n = len(observation["fov"])
        return np.tile([0.0, 0.0, 0.0, 0.0, 1.0], (n, 1)), state


def test_wait_counter_counts_steps_in_place_off_goal_and_restarts_with_the_episode():
    from sb3_sacha.baselines.shield import WaitCounter

    grid = np.zeros((1, 4), dtype=bool)
    env = POMAPFEnv(grid, np.array([[0, 0], [0, 3]]), np.array([[0, 1], [0, 3]]), max_episode_steps=10)
    env.reset()
    counter = WaitCounter()
    np.testing.assert_array_equal(counter(env.instance_views()[0]), [0, 0])
    for expected in ([1, 0], [2, 0]):  # agent 1 stands on its goal: never counted
        env.step(np.array([STAY, STAY]))
        np.testing.assert_array_equal(counter(env.instance_views()[0]), expected)
    np.testing.assert_array_equal(counter(env.instance_views()[0]), [2, 0])  # the same step: the same counts
    env.step(np.array([RIGHT, STAY]))  # agent 0 moves onto its goal
    np.testing.assert_array_equal(counter(env.instance_views()[0]), [0, 0])
    env.reset()
    np.testing.assert_array_equal(counter(env.instance_views()[0]), [0, 0])


@pytest.mark.parametrize("patience", [1, 3])
def test_patience_makes_the_shield_unstick_a_policy_that_keeps_its_agents_waiting(patience):
    """A policy that always stays solves nothing through CS-PIBT; with ``patience`` k its agents wait k steps and
    then follow PIBT's distance order (never colliding), so the instance is solved."""
    grid = np.zeros((4, 4), dtype=bool)
    make = lambda: POMAPFEnv(grid, np.array([[0, 0], [3, 3]]), np.array([[3, 3], [0, 0]]), max_episode_steps=40)  # noqa: E731
    env = make()
    assert run(env, ShieldedPolicy(AlwaysStay(), env, seed=0)) == (False, 0)
    env = make()
    obs, _ = env.reset()
    shield = ShieldedPolicy(AlwaysStay(), env, seed=0, patience=patience)
    for _ in range(patience):  # the policy is kept while the agents have waited fewer than k steps
        actions, _ = shield.predict(obs)
        np.testing.assert_array_equal(actions, [STAY, STAY])
        obs, *_ = env.step(actions)
    assert run_on(env, obs, shield) == (True, 0)


def run_on(env: POMAPFEnv, obs, policy) -> tuple[bool, int]:
    """:func:`run` from the current state of ``env`` instead of a reset."""
    collisions = 0
    while True:
        actions, _ = policy.predict(obs)
        obs, _, terminated, truncated, info = env.step(actions)
        collisions += int(info["collisions"].sum())
        if terminated or truncated:
            return info["episode_metrics"]["success"], collisions


@pytest.mark.parametrize("patience", [0, -1, 1.5, True])
def test_bad_patience_is_refused(patience):
    env = dead_end_env()
    with pytest.raises(ValueError, match="patience must be a positive integer"):
        ShieldedPolicy(AlwaysStay(), env, patience=patience)


@pytest.mark.parametrize("eager", [1, "yes", None])
def test_bad_eager_is_refused(eager):
    with pytest.raises(ValueError, match="eager must be True or False"):
        ShieldedPolicy(AlwaysStay(), dead_end_env(), eager=eager)


def test_patience_with_the_swap_operation_passes_where_patience_alone_deadlocks():
    """An always-staying policy in the dead-end corridor: patience hands the waiting agents to PIBT's distance order,
    which cannot let them pass each other; with the swap step as well (``pibt_swap_patient``) they always do."""
    plain, swapped = [], []
    for seed in range(12):
        for swap, record in ((False, plain), (True, swapped)):
            env = dead_end_env()
            success, collisions = run(env, ShieldedPolicy(AlwaysStay(), env, seed=seed, swap=swap, patience=1))
            assert collisions == 0
            record.append(success)
    assert all(swapped), swapped
    assert not all(plain), "the layout must be one that patience alone fails on"


class StayOrLeft:
    """Every agent prefers to stay (0.7), then to go left (0.3)."""

    def action_probabilities(self, observation, state=None, episode_start=None):
        n = len(observation["fov"])
        return np.tile([0.0, 0.0, 0.3, 0.0, 0.7], (n, 1)), state


def test_the_eager_shield_lets_no_agent_wait_off_its_goal_by_the_policys_choice():
    """CS-PIBT keeps a policy that always stays; the eager shield drops the stay of agents off their goals, so they
    move (by PIBT's distance order when the policy ranks no move) and the instance is solved."""
    grid = np.zeros((4, 4), dtype=bool)
    make = lambda: POMAPFEnv(grid, np.array([[0, 0], [3, 3]]), np.array([[3, 3], [0, 0]]), max_episode_steps=40)  # noqa: E731
    env = make()
    assert run(env, ShieldedPolicy(AlwaysStay(), env, seed=0)) == (False, 0)
    env = make()
    assert run(env, ShieldedPolicy(AlwaysStay(), env, seed=0, eager=True)) == (True, 0)


def test_the_eager_shield_keeps_the_policys_order_of_moves_and_the_stay_of_agents_on_their_goals():
    # agent 0 travels right to (0, 3); agent 1 stands on its goal (2, 2)
    grid = np.zeros((3, 4), dtype=bool)
    env = POMAPFEnv(grid, np.array([[0, 1], [2, 2]]), np.array([[0, 3], [2, 2]]), max_episode_steps=10)
    obs, _ = env.reset()
    actions, _ = ShieldedPolicy(StayOrLeft(), env, seed=0, eager=True).predict(obs, deterministic=True)
    np.testing.assert_array_equal(actions, [LEFT, STAY])  # the policy's next choice, away from the goal; agent 1 stays
    actions, _ = ShieldedPolicy(StayOrLeft(), env, seed=0).predict(obs, deterministic=True)
    np.testing.assert_array_equal(actions, [STAY, STAY])
    for seed in range(5):  # sampled, agent 0 can only draw its one move left (agent 1 draws from its own 0.3 / 0.7)
        actions, _ = ShieldedPolicy(StayOrLeft(), env, seed=seed, eager=True).predict(obs, deterministic=False)
        assert actions[0] == LEFT


# ---------------------------------------------------------------------------------------------------- leaders
@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 12), count=st.integers(0, 14))
def test_leading_agents_are_the_highest_priorities_off_their_goals(seed, n, count):
    rng = np.random.default_rng(seed)
    priorities = rng.integers(0, 4, size=n) + rng.random(n).round(1)  # ties happen
    on_goal = rng.random(n) < 0.4
    leaders = leading_agents(priorities, on_goal, count)
    off = np.flatnonzero(~on_goal)
    assert len(leaders) == min(count, len(off)) and len(set(leaders.tolist())) == len(leaders)
    assert not on_goal[leaders].any()
    rest = np.setdiff1d(off, leaders)
    if len(leaders) and len(rest):
        assert priorities[leaders].min() >= priorities[rest].max()
        tied = rest[priorities[rest] == priorities[leaders].min()]
        assert (tied > leaders[priorities[leaders] == priorities[leaders].min()].max()).all()  # ties: lower index first


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 12), count=st.integers(1, 14),
       share=st.floats(0.01, 1.0, allow_nan=False))
def test_a_leader_share_caps_the_leaders_at_that_share_of_the_agents_off_their_goals(seed, n, count, share):
    rng = np.random.default_rng(seed)
    priorities = rng.integers(0, 4, size=n) + rng.random(n).round(1)
    on_goal = rng.random(n) < 0.4
    off = int((~on_goal).sum())
    capped = leading_agents(priorities, on_goal, count, share)
    assert len(capped) == (min(count, max(1, int(np.floor(share * off)))) if off else 0)
    np.testing.assert_array_equal(capped, leading_agents(priorities, on_goal, count)[:len(capped)])  # the top ones


class AlwaysAway:
    """Every agent prefers the move that takes it farthest from its goal, then the others by the same order."""

    def __init__(self, env: POMAPFEnv) -> None:
        self.env = env

    def action_probabilities(self, observation, state=None, episode_start=None):
        view = self.env.instance_views()[0]
        grid, positions, distances = view.grid, view.positions, view.instance.distances
        usable = usable_actions(grid, positions)
        probs = np.zeros((len(positions), 5))
        for i, (r, c) in enumerate(positions):
            ahead = [distances[i, r + dr, c + dc] if usable[i, a] else -1.0 for a, (dr, dc) in enumerate(DELTAS)]
            probs[i] = np.exp(np.array(ahead, dtype=float))
        return probs, state


def test_the_leader_plans_by_distance_whatever_the_policy_prefers():
    """With ``leaders=1`` the agent of the highest priority off its goal takes PIBT's move towards its goal although
    the policy ranks it last; every other agent keeps the policy's first choice."""
    grid = np.zeros((5, 5), dtype=bool)
    env = POMAPFEnv(grid, np.array([[2, 2], [0, 0], [4, 4]]), np.array([[2, 4], [0, 4], [4, 0]]), max_episode_steps=20)
    obs, _ = env.reset()
    shield = ShieldedPolicy(AlwaysAway(env), env, seed=0, leaders=1)
    priorities, _ = shield.planning_inputs(env.instance_views()[0], True, None)
    leader = int(np.argmax(priorities))
    distances = env.instance.distances
    actions, _ = shield.predict(obs, deterministic=True)
    plain, _ = ShieldedPolicy(AlwaysAway(env), env, seed=0).predict(obs, deterministic=True)
    r, c = env.positions[leader]
    dr, dc = DELTAS[actions[leader]]
    assert distances[leader, r + dr, c + dc] == distances[leader, r, c] - 1  # the leader heads for its goal
    pr, pc = DELTAS[plain[leader]]
    assert distances[leader, r + pr, c + pc] > distances[leader, r, c]  # without a leader it follows the policy away
    others = np.arange(3) != leader
    np.testing.assert_array_equal(actions[others], plain[others])


@pytest.mark.parametrize("swap", [False, True])
def test_a_leader_solves_what_an_always_staying_policy_never_would(swap):
    """CS-PIBT keeps an always-staying policy where it is; with a leader, the agents take turns at the head of the
    priorities and each walks to its goal, as PIBT's leader does, so the instance is solved."""
    grid = np.zeros((5, 5), dtype=bool)
    grid[2, 1:4] = True
    starts, goals = np.array([[0, 0], [4, 4], [0, 4], [4, 0]]), np.array([[4, 4], [0, 0], [4, 0], [0, 4]])
    make = lambda: POMAPFEnv(grid, starts, goals, max_episode_steps=80)  # noqa: E731
    env = make()
    assert run(env, ShieldedPolicy(AlwaysStay(), env, seed=0, swap=swap)) == (False, 0)
    for seed in range(4):
        env = make()
        assert run(env, ShieldedPolicy(AlwaysStay(), env, seed=seed, swap=swap, leaders=1)) == (True, 0)


@pytest.mark.parametrize("leaders", [-1, 1.5, True, "1"])
def test_bad_leaders_are_refused(leaders):
    with pytest.raises(ValueError, match="leaders must be a non-negative integer"):
        ShieldedPolicy(AlwaysStay(), dead_end_env(), leaders=leaders)


def test_a_leader_share_leaves_the_policy_half_of_the_agents_off_their_goals():
    """With four leaders and two agents off their goals, both plan by distance; capped at half of them, only the one
    of the higher priority does and the other keeps the policy's move away from its goal."""
    grid = np.zeros((5, 5), dtype=bool)
    env = POMAPFEnv(grid, np.array([[2, 2], [0, 0]]), np.array([[2, 4], [0, 4]]), max_episode_steps=20)
    obs, _ = env.reset()
    distances = env.instance.distances

    def heads_home(actions):
        return [distances[i, r + DELTAS[a][0], c + DELTAS[a][1]] < distances[i, r, c]
                for i, ((r, c), a) in enumerate(zip(env.positions, actions))]

    full = ShieldedPolicy(AlwaysAway(env), env, seed=0, leaders=4)
    assert heads_home(full.predict(obs, deterministic=True)[0]) == [True, True]
    half = ShieldedPolicy(AlwaysAway(env), env, seed=0, leaders=4, leader_share=0.5)
    priorities, _ = half.planning_inputs(env.instance_views()[0], True, None)
    leader = int(np.argmax(priorities))
    assert heads_home(half.predict(obs, deterministic=True)[0]) == [i == leader for i in range(2)]


@pytest.mark.parametrize("leader_share, leaders, message", [
    (0.0, 4, "leader_share must be a number in"), (1.5, 4, "leader_share must be a number in"),
    (float("nan"), 4, "leader_share must be a number in"), (True, 4, "leader_share must be a number in"),
    ("0.5", 4, "leader_share must be a number in"), (0.5, 0, "leader_share needs leaders > 0")])
def test_bad_leader_shares_are_refused(leader_share, leaders, message):
    with pytest.raises(ValueError, match=message):
        ShieldedPolicy(AlwaysStay(), dead_end_env(), leaders=leaders, leader_share=leader_share)
