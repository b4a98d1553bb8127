"""CS-PIBT, the collision shield of Veerapaneni, Wang, Ren, Jakobsson, Li and Likhachev ("Improving Learnt Local
MAPF Policies with Heuristic Search", ICAPS 2024): a learnt policy's action distributions become collision-free
joint actions.

A policy's greedy joint action collides whenever two agents want the same cell. Freezing the colliding agents
(a naive shield) then deadlocks. CS-PIBT runs one step of PIBT (:func:`~sb3_sacha.baselines.pibt.pibt_actions`)
with each agent's candidate cells ordered by the policy instead of by distance to goal. The result is the
policy's own choice whenever it is collision-free. When it is not, higher-priority agents keep their choice,
and the others take their next most probable cell or are pushed along by priority inheritance.

Choices, where the paper leaves room:

* preferences: candidates are ordered by the policy's probability, highest first. Equal probabilities go by
  distance to goal, then at random (which matters for one-hot baselines, whose other four actions all tie).
  Off-map and obstacle cells are never candidates, whatever their probability.
* agent priorities: PIBT's own dynamic priorities (:class:`~sb3_sacha.baselines.pibt.PIBTPriorities`): +1 per
  step off the goal, back to a fractional part on it, farther agents first at the start. This is the authors'
  implementation's choice. It is not the probability of the preferred action: priorities that grow while an
  agent waits are what lets PIBT break deadlocks.
* ``deterministic=False``: each agent's first choice is sampled from its distribution over its usable actions
  (the authors mask unusable actions before sampling as well). The remaining candidates follow in order of
  probability. The paper studies such sampled orders, which stop the same deadlock from repeating.
  ``deterministic=True`` orders by probability alone.
"""

from __future__ import annotations

import numbers
import sys
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from sb3_sacha.baselines.binding import InstanceView
from sb3_sacha.baselines.pibt import PrioritisedPolicy, pibt_actions, usable_actions
from sb3_sacha.envs.config import N_ACTIONS, STAY

__all__ = ["ActionProbabilityModel", "Predictor", "ShieldedPolicy", "WaitCounter", "shield_actions"]

#: ``(observation, state, episode_start) -> ((rows, 5) action probabilities, next state)``
ProbabilityFunction = Callable[[Any, Any, Any], tuple[np.ndarray, Any]]


class Predictor(Protocol):
    """Anything with SB3's ``predict``: ``(actions (rows,), next state)``."""

    def predict(self, observation: Any, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]: ...


class ActionProbabilityModel(Protocol):
    """A model that gives its action distributions: ``((rows, 5) probabilities, next state)``."""

    def action_probabilities(self, observation: Any, state: Any = None,
                             episode_start: np.ndarray | None = None) -> tuple[np.ndarray, Any]: ...


def __getattr__(name: str) -> Any:
    if name == "sacha_action_probabilities":  # defined on the SACHA side: importing it here would import torch
        from sb3_sacha.evaluation.policies import sacha_action_probabilities

        return sacha_action_probabilities
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _check_probs(action_probs: Any, n: int) -> np.ndarray:
    probs = np.asarray(action_probs, dtype=np.float64)
    if probs.shape != (n, N_ACTIONS):
        raise ValueError(f"action_probs must have shape ({n}, {N_ACTIONS}), got {probs.shape}")
    if not np.isfinite(probs).all() or (probs < 0).any():
        raise ValueError("action_probs must be finite and non-negative")
    return probs


def _sample_first(probs: np.ndarray, usable: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(n,) one action per agent drawn from ``probs`` restricted to its usable actions; -1 where they sum to 0."""
    cumulative = np.cumsum(np.where(usable, probs, 0.0), axis=1)
    total = cumulative[:, -1]
    draw = rng.random(len(probs)) * total
    # action k is drawn when cumulative[k - 1] <= draw < cumulative[k], so never one of weight 0
    first = np.minimum((cumulative <= draw[:, None]).sum(axis=1), N_ACTIONS - 1)
    return np.where(total > 0, first, -1)


def shield_actions(
    grid: np.ndarray,
    distances: np.ndarray,
    positions: np.ndarray,
    action_probs: np.ndarray,
    priorities: np.ndarray,
    rng: np.random.Generator | None = None,
    sample: bool = False,
    swap: bool = False,
) -> np.ndarray:
    """(n,) int64 collision-free actions of the agents of one instance, by CS-PIBT (see the module docstring).

    :param grid: (rows, cols) bool obstacle grid.
    :param distances: (n, rows, cols) distance of every cell to each agent's goal; orders equally probable actions.
    :param positions: (n, 2) current (row, col) cells.
    :param action_probs: (n, 5) non-negative action probabilities (up, down, left, right, stay); rows need not sum to 1.
    :param priorities: (n,) agent priorities, higher plans first (e.g. :class:`~sb3_sacha.baselines.pibt.PIBTPriorities`).
    :param rng: random tie breaking, and the draws of ``sample``; None breaks ties by action order.
    :param sample: draw each agent's first choice from its distribution (needs ``rng``) instead of taking the most
        probable action.
    :param swap: plan with LaCAM*'s swap operation (``pibt_actions(swap=True)``), beyond CS-PIBT: two agents that
        must pass each other in a corridor back out together instead of deadlocking.
    """
    positions = np.asarray(positions)
    probs = _check_probs(action_probs, len(positions))
    preferences = probs
    if sample:
        if rng is None:
            raise ValueError("sample=True needs an rng")
        first = _sample_first(probs, usable_actions(grid, positions), rng)
        preferences = probs.copy()
        drawn = np.flatnonzero(first >= 0)
        preferences[drawn, first[drawn]] = np.inf  # ahead of every probability
    return pibt_actions(grid, distances, positions, priorities, preferences=preferences, rng=rng, swap=swap)


def _probability_function(model: Any) -> ProbabilityFunction | None:
    """``model.action_probabilities``; for a SACHA model or policy, its actor's (the adapter lives on the SACHA side,
    :func:`sb3_sacha.evaluation.policies.sacha_probability_function`); None for any other model."""
    own = getattr(model, "action_probabilities", None)
    if callable(own):
        return own
    if "sb3_sacha.sacha" not in sys.modules:
        return None  # no SACHA model can exist yet, and the shield imports no learning code itself
    from sb3_sacha.evaluation.policies import sacha_probability_function

    return sacha_probability_function(model)


def leading_agents(priorities: np.ndarray, on_goal: np.ndarray, count: int, share: float | None = None) -> np.ndarray:
    """Indices of the ``count`` agents off their goals of the highest ``priorities`` (ties: the lower index first),
    fewer when fewer are off their goals.

    :param share: if given, at most this share of the agents off their goals lead (rounded down), but at least one
        while any is off its goal.
    """
    off = np.flatnonzero(~np.asarray(on_goal, dtype=bool))
    if share is not None:
        count = min(count, max(1, int(np.floor(share * len(off)))))
    order = np.argsort(-np.asarray(priorities, dtype=np.float64)[off], kind="stable")
    return off[order[:count]]


class WaitCounter:
    """For every instance, how many steps in a row each agent has stood on the same cell off its goal.

    Called once per step with an :class:`InstanceView`; a new episode (another instance, or a step counter that goes
    back) starts the counts at 0, and a repeated call at the same step returns the same counts.
    """

    def __init__(self) -> None:
        self._last: dict[int, tuple[Any, int, np.ndarray, np.ndarray]] = {}

    def __call__(self, view: InstanceView) -> np.ndarray:
        last = self._last.get(view.index)
        if last is None or last[0] is not view.instance or view.step < last[1]:
            counts = np.zeros(view.num_agents, dtype=np.int64)
        elif view.step == last[1]:
            return last[3]
        else:
            still = (view.positions == last[2]).all(axis=1) & ~view.on_goal
            counts = np.where(still, last[3] + 1, 0)
        self._last[view.index] = (view.instance, view.step, view.positions.copy(), counts)
        return counts


class ShieldedPolicy(PrioritisedPolicy):
    """Any policy with SB3's ``predict``, made collision-free by CS-PIBT (:func:`shield_actions`).

    The action distributions come from:

    * ``model.action_probabilities(observation, state, episode_start) -> (probs, state)`` if the model has it
      (:class:`ActionProbabilityModel`);
    * the actor of a SACHA model (``model.policy``) or of a :class:`~sb3_sacha.sacha.policies.SACHAPolicy`, with
      the GRU memory carried in ``state`` exactly as ``SACHA.predict`` carries it (same input, same output);
    * otherwise a one-hot of ``model.predict(...)``'s action (:class:`Predictor`: scripted baselines, other SB3
      models).

    ``predict`` returns ``(actions, state)`` with the model's ``state``, so the wrapper is a drop-in replacement.
    The shield reads the map, goals and positions from the environment, so it must be bound to the environment
    that produced the observation. PIBT's priorities follow its episodes as in
    :class:`~sb3_sacha.baselines.PIBTPolicy`.

    :param model: a SACHA model, a SACHA policy, or anything with SB3's ``predict``.
    :param env: a :class:`~sb3_sacha.envs.POMAPFEnv` or an :class:`~sb3_sacha.envs.AgentVecEnv` (wrappers are unwrapped).
    :param seed: seed of the tie breaks and of the first choices sampled with ``deterministic=False``.
    :param swap: plan with PIBT's swap operation (see :func:`shield_actions`; the shield named ``pibt_swap``).
    :param patience: beyond CS-PIBT: an agent that has stood on the same cell off its goal for ``patience`` steps in a
        row (:class:`WaitCounter`; a cancelled move counts) ignores the policy at the next step and takes PIBT's own
        order, by distance to goal. None (default) never does; 1 is the shield named ``pibt_patient``. The policy
        still leads every agent that moved; the planner unsticks the ones it keeps waiting.
    :param eager: beyond CS-PIBT: the policy's probability of staying is dropped for every agent off its goal, so
        that it waits only when no move is left to it (the planner's choice, as PIBT itself never waits by choice);
        the policy still orders its moves. False (default) keeps CS-PIBT's order; the shields named ``*_eager``.
    :param leaders: beyond CS-PIBT: in every instance, this many agents off their goals, those of the highest PIBT
        priorities, ignore the policy and take PIBT's own order, by distance to goal. PIBT's guarantee that the agent of
        the highest priority reaches its goal (Okumura et al., AIJ 2022) then holds for the shielded policy too, and an
        agent the policy keeps from its goal rises in priority until it leads. 0 (default) keeps CS-PIBT; 1 is the
        shields named ``*_led``, 4 the shield ``pibt_led4``. The policy leads every other agent.
    :param leader_share: with ``leaders``: at most this share of the agents off their goals lead (rounded down, at
        least one while any is off its goal). None (default): always ``leaders`` of them. 0.5 with ``leaders=4`` is the
        shield ``pibt_led4_half``: at least as many agents follow the policy as lead, so the last few agents off their
        goals are not all planned by distance, which can leave two of them in PIBT's standing deadlock at a dead end
        (the one outside, of the higher priority, waits for the one inside, which has no other way out;
        docs/baselines.md).
    """

    def __init__(self, model: Any, env: Any, seed: int | None = None, swap: bool = False,
                 patience: int | None = None, eager: bool = False, leaders: int = 0,
                 leader_share: float | None = None) -> None:
        if not callable(getattr(model, "predict", None)) and not callable(getattr(model, "action_probabilities", None)):
            raise TypeError(f"ShieldedPolicy needs a model with predict(), got {type(model).__name__}")
        if patience is not None and (isinstance(patience, bool) or not isinstance(patience, int) or patience < 1):
            raise ValueError(f"patience must be a positive integer or None, got {patience!r}")
        if not isinstance(eager, (bool, np.bool_)):
            raise ValueError(f"eager must be True or False, got {eager!r}")
        if isinstance(leaders, (bool, np.bool_)) or not isinstance(leaders, (int, np.integer)) or leaders < 0:
            raise ValueError(f"leaders must be a non-negative integer, got {leaders!r}")
        if leader_share is not None:
            if isinstance(leader_share, bool) or not isinstance(leader_share, numbers.Real) or not 0.0 < leader_share <= 1.0:
                raise ValueError(f"leader_share must be a number in (0, 1] or None, got {leader_share!r}")
            if not leaders:
                raise ValueError("leader_share needs leaders > 0: it caps how many of the leaders lead")
        self.model = model
        self.swap = bool(swap)
        self.patience = patience
        self.eager = bool(eager)
        self.leaders = int(leaders)
        self.leader_share = None if leader_share is None else float(leader_share)
        self.waits = WaitCounter()
        super().__init__(env, seed)

    def action_probabilities(
        self,
        observation: Any,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """(rows, 5) action probabilities of the wrapped model and its next ``state`` (see the class docstring)."""
        probabilities = _probability_function(self.model)
        if probabilities is not None:
            return probabilities(observation, state, episode_start)
        actions, next_state = self.model.predict(observation, state, episode_start, deterministic)
        actions = np.asarray(actions, dtype=np.int64).reshape(-1)
        return np.eye(N_ACTIONS)[actions], next_state

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """Collision-free actions, one per row, and the model's next ``state``."""
        probs, next_state = self.action_probabilities(observation, state, episode_start, deterministic)
        views = self.env.instance_views()
        probs = _check_probs(probs, views[-1].rows.stop)

        def plan(view: InstanceView) -> np.ndarray:
            priorities, rng = self.planning_inputs(view, deterministic, episode_start)
            own = probs[view.rows].copy()
            if self.eager:  # off its goal, an agent stays only when the planner finds no move for it
                own[~view.on_goal, STAY] = 0.0
            if self.patience is not None:  # agents kept waiting too long plan by distance, as PIBT does
                own[self.waits(view) >= self.patience] = 0.0
            if self.leaders:  # the highest priorities off their goals plan by distance, as PIBT's leader does
                own[leading_agents(priorities, view.on_goal, self.leaders, self.leader_share)] = 0.0
            return shield_actions(view.grid, view.distances, view.positions, own,
                                  priorities, rng=rng, sample=not deterministic, swap=self.swap)

        return self.each_instance(plan, views), next_state
