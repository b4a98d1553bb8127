"""Rewards (Table I), HuRL reward shaping (Eq. 1), termination and episode metrics for a batch of instances."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sb3_sacha.envs.config import DEFAULT_VERTEX_CONFLICTS, STAY, RewardConfig
from sb3_sacha.envs.engine import GridBatch, Instance


@dataclass(frozen=True)
class EpisodeRules:
    """Per-instance episode settings: reward constants, HuRL's lambda, the discount and the step limit."""

    rewards: RewardConfig = RewardConfig()
    hurl_lambda: float = 0.1
    gamma: float = 0.99
    max_episode_steps: int = 256

    def __post_init__(self) -> None:
        if not 0.0 <= self.hurl_lambda <= 1.0:
            raise ValueError(f"hurl_lambda must lie in [0, 1], got {self.hurl_lambda}")
        if not 0.0 <= self.gamma <= 1.0:
            raise ValueError(f"gamma must lie in [0, 1], got {self.gamma}")
        if self.max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be >= 1, got {self.max_episode_steps}")


def shaped_reward(reward: np.ndarray, heuristic: np.ndarray, hurl_lambda: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    """Eq. 1: r~ = r + (1 - lambda) * gamma * h(s'), with h the negated normalised distance of the new cell."""
    return reward + (1.0 - hurl_lambda) * gamma * heuristic


def completion_times(arrival: np.ndarray, success: bool, max_steps: int) -> np.ndarray:
    """Completion time of each agent: the first step from which it stays on its goal; the step limit on failure."""
    if not success:
        return np.full(arrival.shape, max_steps, dtype=np.int64)
    return arrival.astype(np.int64)


class BatchedEpisodes:
    """A :class:`GridBatch` plus the rules that turn its moves into rewards, episode ends and metrics."""

    def __init__(self, fov_size: int = 9, num_neighbors: int = 3, heuristic_norm: str = "relative",
                 vertex_conflicts: str = DEFAULT_VERTEX_CONFLICTS) -> None:
        self.world = GridBatch(fov_size, num_neighbors, heuristic_norm, vertex_conflicts)
        self.rules: list[EpisodeRules] = []

    def set_instances(self, instances: Sequence[Instance], rules: Sequence[EpisodeRules]) -> None:
        if len(rules) != len(instances):
            raise ValueError("one EpisodeRules per instance is required")
        self.world.set_instances(instances)
        self.rules = list(rules)
        self._build_rule_arrays()
        self._start_episodes(np.arange(self.world.num_instances))

    def replace_instances(self, indices: Sequence[int], instances: Sequence[Instance], rules: Sequence[EpisodeRules]) -> None:
        """Start new episodes on new instances at ``indices``; the other instances' episodes carry on untouched."""
        w = self.world
        before = w.layout
        saved = {name: getattr(self, name).copy() for name in self._ROW_COUNTERS}
        w.replace_instances(indices, instances)
        for b, rule in zip(indices, rules):
            self.rules[b] = rule
        self._build_rule_arrays()
        if w.layout != before:
            # rows are laid out instance after instance, so the kept instances' rows keep their order
            keep = np.ones(w.num_instances, dtype=bool)
            keep[np.asarray(indices)] = False
            keep_new = keep[w.layout.row_instance]
            keep_old = keep[before.row_instance]
            for name, old in saved.items():
                fresh = np.zeros(w.num_agents, dtype=old.dtype)
                fresh[keep_new] = old[keep_old]
                setattr(self, name, fresh)
        self._start_episodes(np.asarray(indices))

    _ROW_COUNTERS = ("arrival", "agent_collisions", "returns", "last_collided")

    def _build_rule_arrays(self) -> None:
        w = self.world
        per_row = w.layout.row_instance
        table = np.array(
            [
                (r.rewards.move, r.rewards.stay_on_goal, r.rewards.stay_off_goal, r.rewards.collision, r.rewards.goal,
                 r.rewards.arrive, r.rewards.leave, r.hurl_lambda, r.gamma)
                for r in self.rules
            ],
            dtype=np.float64,
        )[per_row]
        (self._r_move, self._r_stay_on, self._r_stay_off, self._r_collision, self._r_goal, self._r_arrive, self._r_leave,
         self._lambda, self._gamma) = table.T.astype(np.float32)
        self.max_steps = np.array([r.max_episode_steps for r in self.rules], dtype=np.int64)
        if len(getattr(self, "steps", ())) != w.num_instances:
            self.steps = np.zeros(w.num_instances, dtype=np.int64)
        if len(getattr(self, "arrival", ())) != w.num_agents:
            self.arrival = np.zeros(w.num_agents, dtype=np.int64)
            self.agent_collisions = np.zeros(w.num_agents, dtype=np.int64)
            self.returns = np.zeros(w.num_agents, dtype=np.float64)
            self.last_collided = np.zeros(w.num_agents, dtype=bool)

    def _start_episodes(self, indices: np.ndarray) -> None:
        w = self.world
        self.steps[indices] = 0
        rows = w.layout.rows_of(indices)
        self.arrival[rows] = 0
        self.agent_collisions[rows] = 0
        self.returns[rows] = 0.0
        self.last_collided[rows] = False
        self._was_on_goal = w.on_goal()

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Advance every instance; return rewards (n,) float32, terminated (B,), truncated (B,), collided (n,)."""
        w = self.world
        actions = np.asarray(actions)
        collided = w.step(actions)
        self.steps += 1
        on_goal = w.on_goal()
        stay = actions == STAY
        reward = np.where(stay, np.where(on_goal, self._r_stay_on, self._r_stay_off), self._r_move)
        reward = np.where(collided, self._r_collision, reward)
        heuristic = -w.normalized_goal_distances()
        reward = shaped_reward(reward, heuristic, self._lambda, self._gamma)
        row_instance = w.layout.row_instance
        terminated = w.layout.all_rows(on_goal)
        if terminated.any():
            done_rows = terminated[row_instance]
            reward = np.where(done_rows, self._r_goal, reward)
        truncated = (self.steps >= self.max_steps) & ~terminated
        arrived = on_goal & ~self._was_on_goal
        reward = reward + np.where(arrived, self._r_arrive, 0.0) + np.where(self._was_on_goal & ~on_goal, self._r_leave, 0.0)
        self.arrival[arrived] = self.steps[row_instance[arrived]]
        self._was_on_goal = on_goal
        self.agent_collisions += collided
        self.last_collided = collided
        reward = reward.astype(np.float32)
        self.returns += reward
        return reward, terminated, truncated, collided

    def metrics(self, b: int) -> dict[str, Any]:
        """The episode record of instance ``b`` (call when its episode ends)."""
        w = self.world
        rows = w.layout.slice(b)
        success = bool(w.on_goal()[rows].all())
        max_steps = int(self.max_steps[b])
        times = completion_times(self.arrival[rows], success, max_steps)
        return {
            "success": success,
            "steps": int(self.steps[b]),
            "completion_times": times,
            "avg_step": float(times.mean()),
            "collisions": int(self.agent_collisions[rows].sum()),
            "agent_collisions": self.agent_collisions[rows].copy(),
            "returns": self.returns[rows].copy(),
            "num_agents": rows.stop - rows.start,
            "max_steps": max_steps,
        }
