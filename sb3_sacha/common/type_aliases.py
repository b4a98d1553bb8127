"""Types shared by the replay buffer, the policies and the evaluation: the rows of a batch as tensors, a replay sample,
and the one conversion of an environment's observation into them."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple, TypeVar, overload

import numpy as np
import torch as th
from gymnasium import spaces

__all__ = ["LEGACY_OBSERVATION_KEYS", "POMAPF_KEYS", "ROW_KEYS", "MultiAgentObservation", "MultiAgentReplaySamples",
           "rename_legacy_observation_keys", "row_observation", "to_observation"]

#: keys of an AgentVecEnv observation: a batch of agent rows of one or more instances
ROW_KEYS = ("fov", "neighbor_rows", "instance_start", "position")
#: keys of one POMAPFEnv observation: the agents of a single instance
POMAPF_KEYS = ("fov", "neighbor_agents")
#: former names of observation keys (kept by model files saved before the rename) -> their names now
LEGACY_OBSERVATION_KEYS = {"group": "instance_start", "neighbors": "neighbor_agents"}


_T = TypeVar("_T")


@overload
def rename_legacy_observation_keys(space: spaces.Dict) -> spaces.Dict: ...
@overload
def rename_legacy_observation_keys(space: _T) -> _T: ...
def rename_legacy_observation_keys(space: Any) -> Any:
    """``space`` with the former names of its keys (:data:`LEGACY_OBSERVATION_KEYS`) replaced by today's: the
    observation space of a model file saved before the rename as the one the environments have now.

    :param space: an observation space read from a model file; anything but a Dict with a former key is returned as
        it is.
    """
    if not isinstance(space, spaces.Dict) or not any(old in space.spaces for old in LEGACY_OBSERVATION_KEYS):
        return space
    renamed = {}
    for key, value in space.spaces.items():
        new = LEGACY_OBSERVATION_KEYS.get(key, key)
        renamed[key if new in space.spaces else new] = value  # a space holding both names keeps them both
    return spaces.Dict(renamed)


class MultiAgentObservation(NamedTuple):
    """Observations of a batch of agent rows as tensors (the AgentVecEnv row layout)."""

    fov: th.Tensor  # (B, K, 3, L, L) float32
    slot_mask: th.Tensor  # (B, K) float32, 1 where the slot holds an agent
    neighbor_rows: th.Tensor  # (B, K) long, row within the batch (-1 empty)
    instance_start: th.Tensor  # (B,) long, first row of the row's instance within the batch
    position: th.Tensor  # (B, 2) long, (-1, -1) when unknown


class MultiAgentReplaySamples(NamedTuple):
    """A batch of whole vector steps: ``steps`` x ``rows`` agent transitions, rows of one step contiguous."""

    observations: MultiAgentObservation
    next_observations: MultiAgentObservation
    actions: th.Tensor  # (B,) long
    rewards: th.Tensor  # (B,) reward, or the discounted sum of the n rewards with n-step returns
    dones: th.Tensor  # (B,) 1 where the episode terminated (not on truncation)
    hidden: th.Tensor  # (B, H) recurrent hidden state before the observation
    weights: th.Tensor  # (B,) 1 / M(e), normalised to mean 1 (Eq. 4's per-experience average)
    discounts: th.Tensor | None = None  # (B,) gamma^m of the bootstrap after m steps (n-step returns only)
    next_hidden: th.Tensor | None = None  # (B, H) stored hidden state before the next observation (n-step returns only)


def row_observation(obs: Mapping[str, Any], positions: Any = None) -> dict[str, Any]:
    """An environment's observation in the AgentVecEnv row layout (:data:`ROW_KEYS`).

    An AgentVecEnv observation is returned as it is; the agents of one POMAPFEnv observation (:data:`POMAPF_KEYS`)
    become the rows of a single instance: ``neighbor_rows`` are its ``neighbor_agents``, ``instance_start`` is 0.

    :param obs: an AgentVecEnv or a POMAPFEnv observation (arrays or tensors).
    :param positions: (n, 2) cells of a POMAPFEnv observation's agents (``env.positions``), which the communication
        graph needs; (-1, -1) when not given. Ignored for an AgentVecEnv observation, which carries its own.
    """
    if "neighbor_rows" in obs:
        return dict(obs)
    n = len(obs["fov"])
    position = np.full((n, 2), -1, dtype=np.int64) if positions is None else np.asarray(positions, dtype=np.int64)
    return {**obs, "neighbor_rows": obs["neighbor_agents"], "instance_start": np.zeros((n, 1), dtype=np.int64),
            "position": position}


def to_observation(obs: Mapping[str, Any], device: th.device | str, positions: Any = None) -> MultiAgentObservation:
    """The rows of an environment's observation (see :func:`row_observation`) as tensors on ``device``.

    :param obs: an AgentVecEnv or a POMAPFEnv observation, or rows read back from the replay buffer (arrays or
        tensors).
    :param device: where the tensors go.
    :param positions: the agents' cells of a POMAPFEnv observation (:func:`row_observation`).
    """
    rows = row_observation(obs, positions)

    def tensor(value: Any, dtype: th.dtype) -> th.Tensor:
        return th.as_tensor(value if isinstance(value, th.Tensor) else np.asarray(value), device=device).to(dtype)

    neighbor_rows = tensor(rows["neighbor_rows"], th.long)
    return MultiAgentObservation(
        fov=tensor(rows["fov"], th.float32),
        slot_mask=(neighbor_rows >= 0).float(),
        neighbor_rows=neighbor_rows,
        instance_start=tensor(rows["instance_start"], th.long).reshape(-1),
        position=tensor(rows["position"], th.long).reshape(-1, 2),
    )
