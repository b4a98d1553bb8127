"""Outcome-equivalent labels of the planner warm start (``DAggerSettings(labels="outcome_equivalent")``, beyond the
paper): which actions widen a label, that they never change the joint outcome, the set loss, and its wiring."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_sacha import SACHA, AgentVecEnv
from sb3_sacha.envs import GridBatch, make_instance, make_pomapf, random_grid, sample_instance
from sb3_sacha.envs.config import DOWN, LEFT, RIGHT, STAY, UP, VERTEX_CONFLICT_RULES
from sb3_sacha.envs.view import InstanceView
from sb3_sacha.sacha import imitation
from sb3_sacha.sacha.imitation import DAggerSettings, cloning_loss, outcome_equivalent_masks, set_cloning_loss

CORRIDOR = np.zeros((1, 5), dtype=bool)


def view_of(grid: np.ndarray, starts: list[tuple[int, int]], goals: list[tuple[int, int]]) -> InstanceView:
    instance = make_instance(grid, np.array(starts), np.array(goals))
    return InstanceView(0, slice(0, len(starts)), instance, np.array(starts), 0)


def actions_of(mask: int) -> set[int]:
    return {action for action in range(5) if mask >> action & 1}


def test_a_follower_kept_behind_a_kept_agent_may_push_towards_its_goal() -> None:
    # agent 0 travels right; agent 1 stands on its goal in front of it, and the expert keeps both
    view = view_of(CORRIDOR, [(0, 0), (0, 1)], [(0, 4), (0, 1)])
    masks = outcome_equivalent_masks([view], np.array([STAY, STAY]))
    assert actions_of(masks[0]) == {STAY, RIGHT}
    assert actions_of(masks[1]) == {STAY}  # on its goal: no move brings it closer


def test_a_follower_of_a_leader_that_moves_keeps_its_label() -> None:
    view = view_of(CORRIDOR, [(0, 0), (0, 1)], [(0, 4), (0, 3)])
    masks = outcome_equivalent_masks([view], np.array([STAY, RIGHT]))  # the leader leaves: a push would be a move
    assert actions_of(masks[0]) == {STAY} and actions_of(masks[1]) == {RIGHT}


def test_pushes_away_from_the_goal_and_moves_labelled_otherwise_are_not_added() -> None:
    # agent 0's goal lies to its right, agent 1 is kept on its left
    view = view_of(CORRIDOR, [(0, 1), (0, 0)], [(0, 4), (0, 0)])
    assert actions_of(outcome_equivalent_masks([view], np.array([STAY, STAY]))[0]) == {STAY}
    # a label that moves is never widened, even behind a kept agent
    view = view_of(np.zeros((2, 5), dtype=bool), [(0, 0), (0, 1)], [(0, 4), (0, 1)])
    assert actions_of(outcome_equivalent_masks([view], np.array([DOWN, STAY]))[0]) == {DOWN}


def test_rows_follow_each_instance_layout() -> None:
    first = view_of(CORRIDOR, [(0, 0), (0, 1)], [(0, 4), (0, 1)])
    instance = make_instance(CORRIDOR, np.array([(0, 3), (0, 4)]), np.array([(0, 0), (0, 4)]))
    second = InstanceView(1, slice(2, 4), instance, np.array([(0, 3), (0, 4)]), 0)
    masks = outcome_equivalent_masks([first, second], np.array([STAY, STAY, STAY, STAY]))
    assert [actions_of(m) for m in masks] == [{STAY, RIGHT}, {STAY}, {STAY}, {STAY}]  # row 2's goal is to its left


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(2, 20), st.sampled_from(VERTEX_CONFLICT_RULES))
def test_any_choice_within_the_sets_gives_the_labels_joint_outcome(seed: int, agents: int, rule: str) -> None:
    rng = np.random.default_rng(seed)
    grid = random_grid(6, 6, 0.2, rng)
    instance = make_instance(grid, *sample_instance(grid, min(agents, int((~grid).sum())), rng))
    labels = np.where(rng.random(instance.num_agents) < 0.5, STAY, rng.integers(0, 5, instance.num_agents))
    view = InstanceView(0, slice(0, instance.num_agents), instance, instance.starts.copy(), 0)
    masks = outcome_equivalent_masks([view], labels)
    assert all(masks >> labels & 1)  # the label is always in its set
    chosen = np.array([rng.choice(sorted(actions_of(mask))) for mask in masks])
    outcomes = []
    for actions in (labels, chosen):
        world = GridBatch(fov_size=3, num_neighbors=2, vertex_conflicts=rule)
        world.set_instances([instance])
        world.step(actions)
        outcomes.append(world.positions())
    np.testing.assert_array_equal(outcomes[0], outcomes[1])


def test_the_set_loss_is_minus_the_log_of_the_set_probability() -> None:
    logits = th.tensor([[2.0, 0.0, 0.0, 1.0, 0.5], [0.0, 3.0, 0.0, 0.0, 1.0]])
    probs = th.softmax(logits, dim=-1)
    masks = th.tensor([1 << RIGHT | 1 << STAY, 1 << UP | 1 << LEFT])
    loss, accuracy = set_cloning_loss(logits, masks)
    expected = -(th.log(probs[0, RIGHT] + probs[0, STAY]) + th.log(probs[1, UP] + probs[1, LEFT])) / 2
    assert loss.item() == pytest.approx(expected.item(), rel=1e-6)
    assert accuracy == 0.0  # both argmaxes (UP, DOWN) lie outside their sets
    # one action per set: exactly the cross-entropy of the plain labels
    labels = th.tensor([UP, DOWN])
    assert set_cloning_loss(logits, 1 << labels)[0].item() == pytest.approx(cloning_loss(logits, labels)[0].item())
    assert set_cloning_loss(logits, 1 << labels)[1] == 1.0
    with pytest.raises(ValueError, match="at least one"):
        set_cloning_loss(logits, th.tensor([0, 1]))


def test_the_warm_start_trains_on_the_widened_sets(monkeypatch) -> None:
    seen: list[th.Tensor] = []
    plain = []

    def spy(logits: th.Tensor, masks: th.Tensor) -> tuple[th.Tensor, float]:
        seen.append(masks.clone())
        return set_cloning_loss(logits, masks)

    monkeypatch.setattr(imitation, "set_cloning_loss", spy)
    monkeypatch.setattr(imitation, "cloning_loss", lambda logits, labels: plain.append(1) or cloning_loss(logits, labels))

    class KeepEveryone:
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return np.full(observation["fov"].shape[0], STAY), state

    # a crowded 4 x 4 map: with every agent kept, the agents beside a neighbour on their way get a second label
    env = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=10, map_size=4, density=0.0, max_episode_steps=16)
                       for _ in range(2)])
    env.seed(0)
    small = {"features_extractor_kwargs": {"features_dim": 32, "channels": 8, "num_heads": 2}}
    sacha = SACHA("AttnPolicy", env, seed=0, policy_kwargs=small)
    sacha.pretrain(60, expert=KeepEveryone(), settings=DAggerSettings(batch_size=20, labels="outcome_equivalent"))
    assert seen and not plain
    masks = th.cat(seen)
    assert bool(((masks >> STAY) & 1).all())  # the expert's stay is in every set
    assert bool((masks != 1 << STAY).any())  # and some sets hold a push towards the goal
    assert sacha.pretrain_settings["labels"] == "outcome_equivalent"
    with pytest.raises(ValueError, match="labels"):
        DAggerSettings(labels="any")
