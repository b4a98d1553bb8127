"""Multi-agent replay buffer: one entry per vector step holding every agent row, in compact storage."""

from __future__ import annotations

from typing import Any, cast

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import BaseBuffer

from sb3_sacha.common.type_aliases import (
    LEGACY_OBSERVATION_KEYS,
    MultiAgentObservation,
    MultiAgentReplaySamples,
    to_observation,
)

__all__ = ["MultiAgentObservation", "MultiAgentReplayBuffer", "MultiAgentReplaySamples"]


class _ObservationStore:
    """Compact arrays for one set of observations: binary channels uint8, heuristic float16, indices small ints."""

    def __init__(self, size: int, rows: int, slots: int, side: int) -> None:
        self.binary = np.zeros((size, rows, slots, 2, side, side), dtype=np.uint8)
        self.heuristic = np.zeros((size, rows, slots, side, side), dtype=np.float16)
        self.neighbor_rows = np.zeros((size, rows, slots), dtype=np.int32)
        self.instance_start = np.zeros((size, rows), dtype=np.int32)
        self.position = np.zeros((size, rows, 2), dtype=np.int32)

    def write(self, index: int, obs: dict[str, np.ndarray]) -> None:
        fov = obs["fov"]
        self.binary[index] = fov[:, :, :2]
        self.heuristic[index] = fov[:, :, 2]
        self.neighbor_rows[index] = obs["neighbor_rows"]
        self.instance_start[index] = obs["instance_start"].reshape(-1)
        self.position[index] = obs["position"]

    def read(self, steps: np.ndarray, device: th.device, row_steps: np.ndarray | None = None) -> MultiAgentObservation:
        """Observations of all rows of ``steps``; with ``row_steps`` (S, rows), row r of sample i is read from entry
        ``row_steps[i, r]`` instead (rows of one instance must share their entry, so neighbour indices stay valid)."""
        rows = self.binary.shape[1]
        if row_steps is None:
            index: Any = steps
        else:
            index = (row_steps, np.arange(rows)[None, :])
        binary = th.as_tensor(self.binary[index], device=device)
        heuristic = th.as_tensor(self.heuristic[index], device=device)
        fov = th.cat([binary.float(), heuristic.float().unsqueeze(-3)], dim=-3)
        neighbor_rows = self.neighbor_rows[index]
        # rows of the sampled steps are laid out step after step: shift each step's row indices
        offset = (np.arange(len(steps)) * rows)[:, None, None]
        return to_observation({
            "fov": fov.flatten(0, 1),  # (steps * rows, K, 3, L, L)
            "neighbor_rows": np.where(neighbor_rows >= 0, neighbor_rows + offset, -1).reshape(-1, neighbor_rows.shape[-1]),
            "instance_start": (self.instance_start[index] + offset[:, :, 0]).reshape(-1),
            "position": self.position[index].reshape(-1, 2),
        }, device)

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Unpickle a store; one saved before the rename holds ``group`` for ``instance_start``."""
        state = dict(state)
        for old, new in LEGACY_OBSERVATION_KEYS.items():
            if old in state and new not in state:
                state[new] = state.pop(old)
        self.__dict__.update(state)

    _ARRAYS = ("binary", "heuristic", "neighbor_rows", "instance_start", "position")

    @property
    def nbytes(self) -> int:
        return sum(getattr(self, name).nbytes for name in self._ARRAYS)

    def resized(self, size: int) -> _ObservationStore:
        """A store with the first ``size`` entries (views when shrinking), zero-padded when growing."""
        store = _ObservationStore.__new__(_ObservationStore)
        store.__dict__.update({name: _resized(getattr(self, name), size) for name in self._ARRAYS})
        return store


def _resized(array: np.ndarray, size: int) -> np.ndarray:
    """The first ``size`` entries of ``array`` (a view), or ``array`` zero-padded to ``size`` entries."""
    if len(array) >= size:
        return array[:size]
    grown = np.zeros((size, *array.shape[1:]), dtype=array.dtype)
    grown[: len(array)] = array
    return grown


class MultiAgentReplayBuffer(BaseBuffer):
    """Replay buffer of whole vector steps of an :class:`~sb3_sacha.envs.AgentVecEnv`.

    Sampling draws vector steps and returns all their rows, so the critic can gather each agent's neighbours'
    actions and next actions, and the communication layer whole instances, from the same time step. The recurrent
    hidden state before each observation is stored with the transition (stored-state recurrent replay).

    :param buffer_size: capacity in agent transitions (as in SB3: divided by the number of rows).
    :param observation_space: the AgentVecEnv row observation space (a Dict with ``fov``).
    :param action_space: the action space.
    :param device: PyTorch device of the sampled tensors.
    :param n_envs: number of agent rows of the AgentVecEnv.
    :param optimize_memory_usage: not supported (must be False): the observations are stored compactly instead.
    :param handle_timeout_termination: handle timeout termination (due to a time limit) separately: a truncated
        episode bootstraps from its last observation.
    :param hidden_size: size of the stored recurrent hidden state (0 = none).
    :param n_steps: length of the returns (1: the one-step TD target of Eq. 3). With ``n > 1`` a sample sums the
        discounted rewards of up to ``n`` steps of the same episode and bootstraps from the observation after them
        (shorter at an episode end or at the newest entry).
    :param gamma: discount of the n-step sums (SACHA passes its own).
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Dict,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        hidden_size: int = 0,
        n_steps: int = 1,
        gamma: float = 0.99,
    ) -> None:
        super().__init__(buffer_size, observation_space, action_space, device, n_envs=n_envs)
        if int(n_steps) != n_steps or n_steps < 1:
            raise ValueError(f"n_steps must be a positive integer, got {n_steps!r}")
        self.n_steps, self.gamma = int(n_steps), float(gamma)
        if optimize_memory_usage:
            raise ValueError("optimize_memory_usage is not supported by MultiAgentReplayBuffer")
        if not isinstance(observation_space, spaces.Dict) or "fov" not in observation_space.spaces:
            raise ValueError("MultiAgentReplayBuffer needs the AgentVecEnv row observation space (a Dict with 'fov')")
        slots, _, side, _ = cast(spaces.Box, observation_space["fov"]).shape
        self.buffer_size = max(buffer_size // n_envs, 2)
        self.hidden_size = hidden_size
        self.handle_timeout_termination = handle_timeout_termination
        try:
            self.observations = _ObservationStore(self.buffer_size, n_envs, slots, side)
            self.next_observations = _ObservationStore(self.buffer_size, n_envs, slots, side)
            self.actions = np.zeros((self.buffer_size, n_envs), dtype=np.uint8)
            self.rewards = np.zeros((self.buffer_size, n_envs), dtype=np.float32)
            self.dones = np.zeros((self.buffer_size, n_envs), dtype=np.bool_)
            self.timeouts = np.zeros((self.buffer_size, n_envs), dtype=np.bool_)
            self.hidden = np.zeros((self.buffer_size, n_envs, hidden_size), dtype=np.float16)
        except MemoryError:
            # per row of an entry: two observations (binary uint8, heuristic float16, indices int32) and the step's arrays
            per_row = 2 * (slots * side * side * 4 + slots * 4 + 12) + 7 + 2 * hidden_size
            needed = self.buffer_size * n_envs * per_row / 2**30
            raise MemoryError(f"replay buffer: buffer_size={buffer_size} agent rows ({self.buffer_size} steps of {n_envs} "
                              f"rows) needs {needed:,.1f} GiB, more than this machine can allocate; "
                              "lower buffer_size") from None

    _STEP_ARRAYS = ("actions", "rewards", "dones", "timeouts", "hidden")

    def __getstate__(self) -> dict[str, Any]:
        """Pickle only the filled entries of a buffer that is not full (a saved buffer is as big as its content)."""
        return self._resized_state(self.__dict__.copy(), self.pos) if not self.full else self.__dict__.copy()

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state if state["full"] else self._resized_state(state, state["buffer_size"]))

    @classmethod
    def _resized_state(cls, state: dict[str, Any], size: int) -> dict[str, Any]:
        for name in ("observations", "next_observations"):
            state[name] = state[name].resized(size)
        for name in cls._STEP_ARRAYS:
            state[name] = _resized(state[name], size)
        return state

    @property
    def nbytes(self) -> int:
        """Bytes held by the buffer."""
        steps = sum(getattr(self, name).nbytes for name in self._STEP_ARRAYS)
        return self.observations.nbytes + self.next_observations.nbytes + steps

    @property
    def bytes_per_transition(self) -> float:
        return self.nbytes / (self.buffer_size * self.n_envs)

    def add(  # type: ignore[override]
        self,
        obs: dict[str, np.ndarray],
        next_obs: dict[str, np.ndarray],
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
        hidden: np.ndarray | None = None,
    ) -> None:
        self.observations.write(self.pos, obs)
        self.next_observations.write(self.pos, next_obs)
        self.actions[self.pos] = np.asarray(action).reshape(-1)
        self.rewards[self.pos] = reward
        self.dones[self.pos] = done
        if self.handle_timeout_termination:
            self.timeouts[self.pos] = False
            for row in np.flatnonzero(done):  # only finished rows can carry the flag
                self.timeouts[self.pos, row] = infos[row].get("TimeLimit.truncated", False)
        if self.hidden_size and hidden is not None:
            self.hidden[self.pos] = hidden
        self.pos += 1
        if self.pos == self.buffer_size:
            self.full = True
            self.pos = 0

    def sample(self, batch_size: int, env: Any = None) -> MultiAgentReplaySamples:  # type: ignore[override]
        """Sample ``max(1, batch_size // rows)`` vector steps and return all their rows."""
        return self._get_samples(self.sample_steps(batch_size))

    def sample_steps(self, batch_size: int) -> np.ndarray:
        """The buffer indices of ``max(1, batch_size // rows)`` vector steps drawn uniformly (what :meth:`sample` reads),
        for a caller that keeps more per step than the buffer does (``buffer._get_samples(steps)`` then reads them)."""
        upper = self.buffer_size if self.full else self.pos
        if upper == 0:
            raise RuntimeError("the replay buffer is empty")
        return np.random.randint(0, upper, size=max(1, batch_size // self.n_envs))

    def _get_samples(self, steps: np.ndarray, env: Any = None) -> MultiAgentReplaySamples:  # type: ignore[override]
        obs = self.observations.read(steps, self.device)
        instance_start = obs.instance_start.cpu().numpy()
        counts = np.bincount(instance_start, minlength=instance_start.max() + 1)[instance_start].astype(np.float32)
        weights = (1.0 / counts) / np.mean(1.0 / counts)
        common: dict[str, Any] = dict(
            observations=obs,
            actions=self.to_torch(self.actions[steps].reshape(-1).astype(np.int64)),
            hidden=self.to_torch(self.hidden[steps].reshape(len(steps) * self.n_envs, -1).astype(np.float32)),
            weights=self.to_torch(weights),
        )
        if self.n_steps == 1:
            dones = self.dones[steps] & ~self.timeouts[steps]
            return MultiAgentReplaySamples(
                next_observations=self.next_observations.read(steps, self.device),
                rewards=self.to_torch(self.rewards[steps].reshape(-1)),
                dones=self.to_torch(dones.reshape(-1).astype(np.float32)),
                **common,
            )
        returns, last, terminated, discounts, next_hidden = self._n_step(steps)
        return MultiAgentReplaySamples(
            next_observations=self.next_observations.read(steps, self.device, row_steps=last),
            rewards=self.to_torch(returns.reshape(-1)),
            dones=self.to_torch(terminated.reshape(-1).astype(np.float32)),
            discounts=self.to_torch(discounts.reshape(-1)),
            next_hidden=self.to_torch(next_hidden.reshape(len(steps) * self.n_envs, -1).astype(np.float32)),
            **common,
        )

    def _n_step(self, steps: np.ndarray) -> tuple[np.ndarray, ...]:
        """n-step sums for every row of ``steps``: returns, last entry used, terminated, gamma^m, next hidden state."""
        size, n, rows = self.buffer_size, self.n_steps, np.arange(self.n_envs)
        # entries written after each sampled one, up to the write head (the newest entry is pos - 1)
        available = (self.pos - steps) % size if self.full else self.pos - steps
        available = np.where(available == 0, size, available)
        offsets = np.arange(n)
        index = (steps[:, None] + offsets[None, :]) % size  # (S, n)
        ended = self.dones[index]  # (S, n, rows)
        # step k is used while no earlier step of the row ended its episode and entry k exists
        still_running = np.cumprod(np.concatenate([np.ones_like(ended[:, :1]), ~ended[:, :-1]], axis=1), axis=1)
        used = still_running.astype(bool) & (offsets[None, :, None] < available[:, None, None])
        discount_k = self.gamma ** offsets.astype(np.float64)
        returns = (used * self.rewards[index] * discount_k[None, :, None]).sum(axis=1).astype(np.float32)
        length = used.sum(axis=1)  # (S, rows) m >= 1
        last = index[np.arange(len(steps))[:, None], length - 1]  # (S, rows) entry of the bootstrap transition
        terminated = self.dones[last, rows] & ~self.timeouts[last, rows]
        discounts = (self.gamma ** length).astype(np.float32)
        # hidden state before the next observation: stored with the entry after the last one when the episode goes on
        # there; at an episode end (only a truncation matters) or at the newest entry, the last entry's own state
        after = (last + 1) % size
        continues = ~self.dones[last, rows] & (length < available[:, None])
        next_hidden = np.where(continues[..., None], self.hidden[after, rows], self.hidden[last, rows])
        return returns, last, terminated, discounts, next_hidden
