"""SACHA's policies (Section IV-C/D): heuristic-attention actor, optional GCN communication, agent-centred critic."""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any, cast

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import Schedule
from torch import nn
from torch.nn import functional as F

from sb3_sacha.common.layers import GraphConvolution, SlotAttention, SlotEncoder, observation_graph
from sb3_sacha.common.type_aliases import (
    LEGACY_OBSERVATION_KEYS,
    POMAPF_KEYS,
    ROW_KEYS,
    MultiAgentObservation,
    to_observation,
)
from sb3_sacha.common.validation import check_choice
from sb3_sacha.envs.config import N_ACTIONS

#: Named network widths: ``"compact"`` (the default: narrow enough to train on a few CPU cores) and ``"paper"``
#: (the authors' widths).
PRESETS: dict[str, dict[str, Any]] = {
    "compact": {"channels": 32, "residual_blocks": 0, "features_dim": 128, "num_heads": 2},
    "paper": {"channels": 128, "residual_blocks": 3, "features_dim": 256, "num_heads": 2},
}
#: Other names accepted for a preset: ``"cpu"`` is ``"compact"``'s former name, kept by saved models.
PRESET_ALIASES: dict[str, str] = {"cpu": "compact"}


def _shape(value: Any) -> tuple[int, ...] | None:
    shape = getattr(value, "shape", None)
    return tuple(int(size) for size in shape) if shape is not None else None


def _all_finite(value: Any) -> bool:
    if isinstance(value, th.Tensor):
        return bool(th.isfinite(value).all())
    array = np.asarray(value)
    return array.dtype.kind not in "fc" or bool(np.isfinite(array).all())


def _integer_values(value: Any) -> np.ndarray | None:
    """The values of an integer array (None when it is not one: float or other dtypes)."""
    array = value.detach().cpu().numpy() if isinstance(value, th.Tensor) else np.asarray(value)
    return array if array.dtype.kind in "iu" else None


def check_observation(observation: Any, fov_shape: tuple[int, ...], state: Any, episode_start: Any, hidden_size: int,
                      deterministic: Any = False) -> None:
    """ValueError (one line saying what differs) unless ``observation`` is a batch of rows of the policy's space.

    :param observation: an AgentVecEnv observation (``fov`` (rows, K, 3, L, L), ``neighbor_rows`` (rows, K),
        ``instance_start`` (rows, 1), ``position`` (rows, 2)) or a POMAPFEnv one (``fov`` (n, K, 3, L, L),
        ``neighbor_agents`` (n, K)).
    :param fov_shape: the policy's (K, 3, L, L).
    :param state: None or the (rows, hidden_size) hidden state returned by the previous call.
    :param episode_start: None or (rows,) booleans.
    :param hidden_size: the size of the hidden state (0: no memory, ``state`` is ignored).
    :param deterministic: a bool or (rows,) booleans.
    """
    if not isinstance(observation, Mapping):
        raise ValueError(f"observation must be a dict of arrays (keys {', '.join(ROW_KEYS)}), got "
                         f"{type(observation).__name__}")
    layout = ROW_KEYS if "neighbor_rows" in observation else POMAPF_KEYS
    missing = [key for key in layout if key not in observation]
    if missing:
        former = [f"{old!r} is {new!r}'s former name" for old, new in LEGACY_OBSERVATION_KEYS.items()
                  if new in missing and old in observation]
        hint = f" ({'; '.join(former)})" if former else ""
        raise ValueError(f"observation lacks key(s) {', '.join(map(repr, missing))}: expected {', '.join(ROW_KEYS)} "
                         f"(an AgentVecEnv observation) or {', '.join(POMAPF_KEYS)} (a POMAPFEnv observation){hint}")
    rows = _check_fov(observation["fov"], fov_shape)
    _check_indices(observation, layout, rows, fov_shape[0])
    _check_state_and_flags(state, episode_start, deterministic, rows, hidden_size)


def _check_fov(fov: Any, fov_shape: tuple[int, ...]) -> int:
    """The number of rows of a valid ``fov`` batch."""
    shape = _shape(fov)
    K, channels, side = fov_shape[0], fov_shape[1], fov_shape[-1]
    if shape is None:
        raise ValueError(f"observation 'fov' must be an array, got {type(fov).__name__}")
    if shape == tuple(fov_shape):
        raise ValueError(f"observation 'fov' has shape {shape}, one agent's observation: expected a batch of rows "
                         f"(rows, {K}, {channels}, {side}, {side}); add a leading row axis, e.g. fov[None]")
    if len(shape) != 5:
        raise ValueError(f"observation 'fov' has shape {shape}, expected (rows, {K}, {channels}, {side}, {side})")
    rows = shape[0]
    if rows == 0:
        raise ValueError(f"observation 'fov' has shape {shape}, no rows: expected at least one agent's row")
    if shape[1] != K:
        raise ValueError(f"observation 'fov' has K={shape[1]} slots, the model expects K={K} (num_neighbors)")
    if shape[2] != channels or shape[3:] != (side, side):
        raise ValueError(f"observation 'fov' is {shape[2]} x {shape[3]} x {shape[4]} (channels x L x L), the model "
                         f"expects {channels} x {side} x {side} (fov_size={side})")
    if not _all_finite(fov):
        raise ValueError("observation 'fov' holds NaN or infinite values")
    return rows


def _check_indices(observation: Mapping, layout: tuple[str, ...], rows: int, K: int) -> None:
    neighbor_key = "neighbor_rows" if layout is ROW_KEYS else "neighbor_agents"
    expected = {neighbor_key: (rows, K)}
    if layout is ROW_KEYS:
        expected.update(instance_start=(rows, 1), position=(rows, 2))
    for key, wanted in expected.items():
        got = _shape(observation[key])
        if got is None or (got != wanted and not (key == "instance_start" and got == (rows,))):
            raise ValueError(f"observation {key!r} has shape {got}, expected {wanted} for {rows} rows")
        values = _integer_values(observation[key])
        if values is None:
            raise ValueError(f"observation {key!r} must hold integers")
        low, high = (-1, rows - 1) if key == neighbor_key else (0, rows - 1) if key == "instance_start" else (-1, None)
        if values.size and (values.min() < low or (high is not None and values.max() > high)):
            raise ValueError(f"observation {key!r} holds {int(values.min())}..{int(values.max())}, expected row indices in "
                             f"[{low}, {high}] for {rows} rows")


def _check_state_and_flags(state: Any, episode_start: Any, deterministic: Any, rows: int, hidden_size: int) -> None:
    if hidden_size and state is not None:
        got = _shape(state) or np.shape(state)
        if tuple(got) != (rows, hidden_size):
            raise ValueError(f"state has shape {tuple(got)}, expected ({rows}, {hidden_size}): the memory returned by the "
                             "previous predict for these rows, or None")
        if not _all_finite(state):
            raise ValueError("state holds NaN or infinite values")
    for name, value in (("episode_start", episode_start), ("deterministic", deterministic)):
        if value is None or isinstance(value, (bool, np.bool_)) or (name == "deterministic" and isinstance(value, int)):
            continue
        got = cast("tuple[int, ...]", _shape(value)) if _shape(value) is not None else np.shape(value)
        if tuple(got) != (rows,):
            raise ValueError(f"{name} has shape {tuple(got)}, expected ({rows},): one flag per row")


#: how the actor's GRU memory is laid out: ``"every_slot"`` (the paper: a GRU after the encoder of every slot, one
#: hidden state per (agent, slot) that follows the neighbour occupying the slot) or ``"own_slot"`` (one per agent)
SLOT_MEMORIES = ("every_slot", "own_slot")
#: whose weights the neighbour slots' GRU uses with ``slot_memory="every_slot"``: ``"shared"`` (the paper: the one
#: shared encoder, convolutions and GRU, for every slot) or ``"split"`` (one GRU for the agent's own slot, a second
#: one shared by its neighbours' slots; docs/algorithm.md)
SLOT_MEMORY_WEIGHTS = ("shared", "split")


def slot_identities(obs: MultiAgentObservation) -> th.Tensor:
    """(B, K) float: who occupies each slot, as the neighbour's row minus the agent's own row (0 for the agent itself
    and for empty slots). Row offsets within an instance survive any renumbering that keeps instances whole."""
    offsets = (obs.neighbor_rows - obs.neighbor_rows[:, :1]).float()
    return offsets * (obs.neighbor_rows >= 0).float()


def align_slot_memory(slot_hidden: th.Tensor, previous: th.Tensor, current: th.Tensor, slot_mask: th.Tensor) -> th.Tensor:
    """Move each slot's hidden state to the slot its neighbour occupies now.

    :param slot_hidden: (B, K, D) per-slot hidden states after the previous observation (zero in empty slots).
    :param previous: (B, K) slot identities of the previous observation (:func:`slot_identities`).
    :param current: (B, K) slot identities of the current observation.
    :param slot_mask: (B, K) 1 where the current slot holds an agent.
    :return: (B, K, D): slot k carries the hidden state of the neighbour now in slot k, zero for a newcomer and for
        empty slots.
    """
    match = (current.unsqueeze(-1) == previous.unsqueeze(1)).float() * slot_mask.unsqueeze(-1)
    return th.bmm(match, slot_hidden)


class HeuristicAttentionExtractor(BaseFeaturesExtractor):
    """The actor's observation encoder: shared conv encoder per slot, GRU memory, masked multi-head attention.

    ``o_i`` is the sum of the attended slot features (Section IV-C). With ``slot_memory="every_slot"`` (the paper's
    "convolutional layers followed by a GRU" for every slot) each (agent, slot) pair has a hidden state that follows
    the neighbour occupying the slot from step to step (a neighbour that enters the field of view starts from zero);
    with ``"own_slot"`` the GRU runs on the agent's own slot only. The hidden state persists across steps (passed in
    and out explicitly, see :attr:`hidden_size`) and resets at episode start.

    :param observation_space: the AgentVecEnv row space (a Dict with ``fov`` of shape (K, 3, L, L)).
    :param features_dim: size of the slot encodings, of the GRU's hidden state and of ``o_i``.
    :param channels: convolution width.
    :param residual_blocks: residual blocks (0 = plain two-layer stack).
    :param num_heads: attention heads.
    :param memory: use the GRU memory (the module ``memory``); without it the policy keeps no hidden state.
    :param attention_residual: residual connection and LayerNorm around the attention (not in the paper,
        docs/algorithm.md; see :class:`~sb3_sacha.common.layers.SlotAttention`); the critic follows the actor's
        setting.
    :param slot_memory: one of :data:`SLOT_MEMORIES`.
    :param slot_memory_weights: one of :data:`SLOT_MEMORY_WEIGHTS` (used with ``slot_memory="every_slot"``): with
        ``"split"`` the neighbour slots' GRU is the module ``neighbor_memory``.
    """

    _observation_space: spaces.Dict

    def __init__(
        self,
        observation_space: spaces.Dict,
        features_dim: int = 128,
        channels: int = 32,
        residual_blocks: int = 0,
        num_heads: int = 2,
        memory: bool = True,
        attention_residual: bool = True,
        slot_memory: str = "every_slot",
        slot_memory_weights: str = "split",
    ) -> None:
        check_choice("slot_memory", slot_memory, SLOT_MEMORIES)
        check_choice("slot_memory_weights", slot_memory_weights, SLOT_MEMORY_WEIGHTS)
        super().__init__(observation_space, features_dim)
        side = cast(spaces.Box, observation_space["fov"]).shape[-1]
        self.slots = int(cast(spaces.Box, observation_space["fov"]).shape[0])
        self.slot_memory = slot_memory
        self.encoder = SlotEncoder(side, channels, residual_blocks, features_dim)
        self.memory = nn.GRUCell(features_dim, features_dim) if memory else None
        self.attention = SlotAttention(features_dim, num_heads, attention_residual)
        self.slot_memory_weights = slot_memory_weights
        split = memory and slot_memory == "every_slot" and slot_memory_weights == "split"
        self.neighbor_memory = nn.GRUCell(features_dim, features_dim) if split else None

    @property
    def hidden_size(self) -> int:
        """Size of one row's hidden state: D (``own_slot``), or the K x D slot hidden states and the K slot identities
        they were computed for (``every_slot``); 0 without memory."""
        if self.memory is None:
            return 0
        return self.features_dim if self.slot_memory == "own_slot" else self.slots * (self.features_dim + 1)

    def own_hidden(self, hidden: th.Tensor) -> th.Tensor:
        """(B, D): the hidden state of the agent's own slot in a (B, hidden_size) hidden state."""
        return hidden[:, : self.features_dim]

    def forward_memory(self, obs: MultiAgentObservation, hidden: th.Tensor | None) -> tuple[th.Tensor, th.Tensor | None]:
        """Return ``o_i`` (B, D) and the next hidden state (B, hidden_size) (None without memory)."""
        tokens = self.encoder(obs.fov)
        next_hidden = None
        if self.memory is not None and self.slot_memory == "own_slot":
            tokens, next_hidden = self._own_slot_step(tokens, hidden)
        elif self.memory is not None:
            tokens, next_hidden = self._every_slot_step(obs, tokens, hidden)
        return self.attention(tokens, obs.slot_mask), next_hidden

    def _own_slot_step(self, tokens: th.Tensor, hidden: th.Tensor | None) -> tuple[th.Tensor, th.Tensor]:
        """The GRU on slot 0: (tokens with slot 0 replaced by its new hidden state, the new hidden state)."""
        if hidden is None:
            hidden = tokens.new_zeros(tokens.shape[0], self.features_dim)
        next_hidden = self.memory(tokens[:, 0], hidden)  # type: ignore[misc]
        return th.cat([next_hidden.unsqueeze(1), tokens[:, 1:]], dim=1), next_hidden

    def _every_slot_step(self, obs: MultiAgentObservation, tokens: th.Tensor,
                         hidden: th.Tensor | None) -> tuple[th.Tensor, th.Tensor]:
        """The GRU on every slot, each from the hidden state of the neighbour now in it: (the new per-slot hidden
        states as tokens, the next hidden state: those states and the slot identities)."""
        rows, slots, dim = tokens.shape
        identity = slot_identities(obs)
        previous = tokens.new_zeros(rows, slots, dim)
        if hidden is not None:
            previous = align_slot_memory(hidden[:, : slots * dim].reshape(rows, slots, dim), hidden[:, slots * dim:],
                                         identity, obs.slot_mask)
        if self.neighbor_memory is None:
            slot_hidden = self.memory(tokens.reshape(rows * slots, dim), previous.reshape(rows * slots, dim))  # type: ignore[misc]
        else:
            own = self.memory(tokens[:, 0], previous[:, 0])  # type: ignore[misc]
            others = self.neighbor_memory(tokens[:, 1:].reshape(-1, dim), previous[:, 1:].reshape(-1, dim))
            slot_hidden = th.cat([own.unsqueeze(1), others.reshape(rows, slots - 1, dim)], dim=1)
        tokens = slot_hidden.reshape(rows, slots, dim) * obs.slot_mask.unsqueeze(-1)
        return tokens, th.cat([tokens.reshape(rows, slots * dim), identity], dim=1)

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:  # type: ignore[override]
        """SB3 entry point (no hidden state carried): features of the rows in ``observations``."""
        return self.forward_memory(to_observation(observations, observations["fov"].device), None)[0]


def mlp(in_dim: int, width: int, out_dim: int) -> nn.Sequential:
    """Two linear layers with a ReLU between them."""
    return nn.Sequential(nn.Linear(in_dim, width), nn.ReLU(), nn.Linear(width, out_dim))


#: what the SACHA(C) decoder reads: ``"both"`` (o_i and its GCN output ô_i side by side) or ``"communicated"`` (ô_i)
DECODER_INPUTS = ("both", "communicated")
#: what the critic's slot k encodes: ``"own_window"`` (member k's heuristic map in agent i's window, slot k of o_i)
#: or ``"members"`` (member k's own observation of itself: slot 0 of o_k, its own map in its own window)
CRITIC_OBSERVATIONS = ("own_window", "members")
#: whom the critic's Q_i conditions on: i's subgroup and their actions (the paper's agent-centred critic), or i alone
#: (an independent critic Q_i(o_i, a_i), the ablation of Section VI)
CRITIC_SCOPES = ("subgroup", "own")


class SACHAActor(nn.Module):
    """Policy network: features extractor, optional GCN communication (Eq. 2), decoder to 5 action logits.

    :param extractor: the observation encoder (it holds the GRU memory).
    :param communication: add the GCN communication module (SACHA(C)).
    :param gcn_layers: graph convolution layers of the communication module.
    :param gcn_activation: activation of each graph convolution layer.
    :param decoder_input: one of :data:`DECODER_INPUTS` (with communication only).
    """

    optimizer: th.optim.Optimizer  # set by SACHAPolicy

    def __init__(self, extractor: HeuristicAttentionExtractor, communication: bool = False, gcn_layers: int = 2,
                 gcn_activation: type[nn.Module] = nn.Sigmoid, decoder_input: str = "both") -> None:
        super().__init__()
        check_choice("decoder_input", decoder_input, DECODER_INPUTS)
        self.extractor = extractor
        dim = extractor.features_dim
        self.radius = cast(spaces.Box, extractor._observation_space["fov"]).shape[-1] // 2
        self.communication = GraphConvolution(dim, gcn_layers, gcn_activation) if communication else None
        self.decoder_input = decoder_input
        both = communication and decoder_input == "both"
        self.decoder = mlp(2 * dim if both else dim, dim, N_ACTIONS)

    def forward(self, obs: MultiAgentObservation, hidden: th.Tensor | None) -> tuple[th.Tensor, th.Tensor | None]:
        """Return action logits (B, 5) and the next hidden state."""
        features, next_hidden = self.extractor.forward_memory(obs, hidden)
        if self.communication is not None:
            if bool((obs.position < 0).any()):
                raise ValueError("the communication policy needs the rows' positions: use an AgentVecEnv observation")
            adjacency = observation_graph(obs.position, obs.instance_start, self.radius)
            messages = self.communication(features, adjacency)
            features = th.cat([features, messages], dim=-1) if self.decoder_input == "both" else messages
        return self.decoder(features), next_hidden


class AgentCentredCritic(nn.Module):
    """Q_i(o_i, ., a_N(i)) in R^5 from agent i's subgroup only (Section IV-C/E).

    Each member k of i's subgroup is one token: slot k of i's observation (member k's heuristic map in i's window,
    ``observation="own_window"``) or member k's own observation of itself (``"members"``); the tokens of the other
    members carry their one-hot actions; multi-head attention combines them and the decoder outputs one Q-value
    per own action, so the counterfactual baseline (Eq. 6) costs one forward pass. ``n_critics`` heads (twin
    critics) share the slot encoder.

    :param fov_size: L, the side of the field of view.
    :param features_dim: size of the slot encodings and tokens.
    :param channels: convolution width of the slot encoder.
    :param residual_blocks: residual blocks of the slot encoder.
    :param num_heads: attention heads.
    :param n_critics: number of Q heads (2: twin critics, the minimum is taken).
    :param shared_encoder: a slot encoder to use (detached) instead of an own one: the actor's.
    :param own_hidden_size: size of the agent's own actor hidden state the critic reads (``critic_memory``); 0: none.
    :param attention_residual: residual connection and LayerNorm around the attention.
    :param observation: one of :data:`CRITIC_OBSERVATIONS`.
    :param scope: one of :data:`CRITIC_SCOPES`: ``"own"`` masks the other members' tokens and actions out, so that
        Q_i depends on agent i's observation and own action only.
    """

    optimizer: th.optim.Optimizer  # set by SACHAPolicy

    def __init__(self, fov_size: int, features_dim: int = 128, channels: int = 32, residual_blocks: int = 0,
                 num_heads: int = 2, n_critics: int = 2, shared_encoder: SlotEncoder | None = None,
                 own_hidden_size: int = 0, attention_residual: bool = True, observation: str = "own_window",
                 scope: str = "subgroup") -> None:
        super().__init__()
        check_choice("critic_observation", observation, CRITIC_OBSERVATIONS)
        check_choice("critic_scope", scope, CRITIC_SCOPES)
        self.observation = observation
        self.scope = scope
        # a shared encoder (the actor's) is used detached and kept out of this module's parameters
        self._shared_encoder = (shared_encoder,) if shared_encoder is not None else None
        self.encoder = SlotEncoder(fov_size, channels, residual_blocks, features_dim) if shared_encoder is None else None
        self.n_critics = n_critics
        self.action_tokens = nn.ModuleList(nn.Linear(features_dim + N_ACTIONS, features_dim) for _ in range(n_critics))
        self.attentions = nn.ModuleList(SlotAttention(features_dim, num_heads, attention_residual) for _ in range(n_critics))
        self.decoders = nn.ModuleList(mlp(features_dim, features_dim, N_ACTIONS) for _ in range(n_critics))
        # the agent's own actor hidden state, added to its own token (critic_memory); registered last, where the
        # optimizer's saved state expects its parameters
        self.hidden_projection = nn.Linear(own_hidden_size, features_dim) if own_hidden_size else None

    def _load_from_state_dict(self, state_dict: dict[str, Any], prefix: str, *args: Any, **kwargs: Any) -> None:
        """Load ``hidden_projection``'s weights also from their former key ``memory`` (see the changelog)."""
        for name in ("weight", "bias"):
            if f"{prefix}memory.{name}" in state_dict:
                state_dict[f"{prefix}hidden_projection.{name}"] = state_dict.pop(f"{prefix}memory.{name}")
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def forward(self, obs: MultiAgentObservation, neighbor_actions: th.Tensor,
                own_hidden: th.Tensor | None = None) -> th.Tensor:
        """neighbor_actions (B, K, 5) one-hot (zero for slot 0 and empty slots) -> (n_critics, B, 5).

        ``own_hidden`` (B, D): the agent's own actor hidden state after this observation, needed when the critic
        reads it (``critic_memory``).
        """
        fov, slot_mask = obs.fov, obs.slot_mask
        if self.scope == "own":  # an independent critic: agent i's own token only, no neighbour actions
            fov, slot_mask, neighbor_actions = fov[:, :1], th.ones_like(slot_mask[:, :1]), neighbor_actions[:, :1] * 0.0
        elif self.observation == "members":  # member k's own map (slot 0 of its row), all members' rows in the batch
            fov = obs.fov[obs.neighbor_rows.clamp(min=0), 0] * obs.slot_mask[:, :, None, None, None]
        if self._shared_encoder is not None:
            with th.no_grad():
                encoded = self._shared_encoder[0](fov)
        else:
            assert self.encoder is not None  # the own encoder exists without a shared one
            encoded = self.encoder(fov)
        if self.hidden_projection is not None:
            if own_hidden is None:
                raise ValueError("this critic reads the agent's own hidden state (critic_memory): pass own_hidden=")
            own = encoded[:, :1] + self.hidden_projection(own_hidden.detach()).unsqueeze(1)
            encoded = th.cat([own, encoded[:, 1:]], dim=1)
        tokens = th.cat([encoded, neighbor_actions], dim=-1)
        return th.stack([
            decoder(attention(th.relu(embed(tokens)), slot_mask))
            for embed, attention, decoder in zip(self.action_tokens, self.attentions, self.decoders)
        ])


def neighbor_action_onehot(actions: th.Tensor, obs: MultiAgentObservation) -> th.Tensor:
    """(B, K, 5) one-hot actions of each row's neighbours (gathered within the batch), zero for self and empty."""
    rows = obs.neighbor_rows.clamp(min=0)
    onehot = F.one_hot(actions[rows], N_ACTIONS).float() * obs.slot_mask.unsqueeze(-1)
    onehot[:, 0] = 0.0
    return onehot


#: the architecture options a model file records (:func:`with_architecture` writes them out explicitly), with their
#: defaults
ARCHITECTURE = {"target_actor": True, "attention_residual": True, "slot_memory": "every_slot", "slot_memory_weights": "split"}
#: the values of those options for a model file whose ``policy_kwargs`` lack them
LEGACY_ARCHITECTURE = {"target_actor": False, "attention_residual": True, "slot_memory": "own_slot",
                       "slot_memory_weights": "shared"}
EXTRACTOR_OPTIONS = ("attention_residual", "slot_memory", "slot_memory_weights")


def with_architecture(policy_kwargs: Mapping[str, Any] | None, values: Mapping[str, Any] = ARCHITECTURE) -> dict[str, Any]:
    """``policy_kwargs`` with each option of :data:`ARCHITECTURE` it leaves unset set to its value in ``values``.

    SACHA saves the result, so a model file says which architecture it has even when a default changes; a file
    without the keys is completed with :data:`LEGACY_ARCHITECTURE` when loaded.

    :param policy_kwargs: the policy keyword arguments given (None: none).
    :param values: the value of each option of :data:`ARCHITECTURE` left unset.
    """
    kwargs = dict(policy_kwargs or {})
    kwargs.setdefault("target_actor", values["target_actor"])
    extractor_class = kwargs.get("features_extractor_class", HeuristicAttentionExtractor)
    if isinstance(extractor_class, type) and issubclass(extractor_class, HeuristicAttentionExtractor):
        extractor = dict(kwargs.get("features_extractor_kwargs") or {})
        for key in EXTRACTOR_OPTIONS:
            extractor.setdefault(key, values[key])
        kwargs["features_extractor_kwargs"] = extractor
    return kwargs


class SACHAPolicy(BasePolicy):
    """Actor, twin agent-centred critics and their Polyak target (Section IV-C/D).

    ``predict`` carries the actor's recurrent hidden state in SB3's ``state`` argument: (rows, :attr:`hidden_size`).

    :param observation_space: the AgentVecEnv row observation space (a Dict with ``fov`` of shape (K, 3, L, L)).
    :param action_space: the five moves (``Discrete(5)``).
    :param lr_schedule: learning rate schedule (the optimizers start at ``lr_schedule(1)``).
    :param preset: size preset, one of :data:`PRESETS` (``"compact"`` by default) or :data:`PRESET_ALIASES`;
        explicit ``features_extractor_kwargs`` override it.
    :param features_extractor_class: the actor's observation encoder (:class:`HeuristicAttentionExtractor`).
    :param features_extractor_kwargs: keyword arguments of the features extractor.
    :param n_critics: number of Q heads of the critic (2: twin critics).
    :param communication: add the GCN communication module (SACHA(C)).
    :param gcn_layers: graph convolution layers of the communication module.
    :param gcn_activation: activation of each graph convolution layer.
    :param share_features_extractor: give the critic the actor's slot encoder (detached) instead of its own.
    :param target_actor: keep a Polyak-averaged copy of the actor (the paper's θ̄) for the TD target of Eq. 3.
    :param critic_memory: the critic also reads the agent's own actor hidden state (its observation history,
        detached).
    :param critic_observation: what the critic encodes of each subgroup member, one of :data:`CRITIC_OBSERVATIONS`.
    :param critic_scope: whom Q_i conditions on, one of :data:`CRITIC_SCOPES` (``"subgroup"``: the paper's
        agent-centred critic; ``"own"``: an independent critic, for the ablation).
    :param decoder_input: what the SACHA(C) decoder reads, one of :data:`DECODER_INPUTS`.
    :param anchor_actor: keep a frozen copy of the actor, the anchor of SACHA's ``anchor_coef`` (set by SACHA).
    :param optimizer_class: the optimizer of the actor and of the critic.
    :param optimizer_kwargs: additional keyword arguments of the optimizers (excluding the learning rate).
    :param normalize_images: ignored (the observations are not images to normalise); kept for SB3's signature.
    """

    observation_space: spaces.Dict
    features_extractor_class: type[HeuristicAttentionExtractor]

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Discrete,
        lr_schedule: Schedule,
        preset: str = "compact",
        features_extractor_class: type[HeuristicAttentionExtractor] = HeuristicAttentionExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        n_critics: int = 2,
        communication: bool = False,
        gcn_layers: int = 2,
        gcn_activation: type[nn.Module] = nn.Sigmoid,
        share_features_extractor: bool = False,
        target_actor: bool = True,
        critic_memory: bool = False,
        critic_observation: str = "own_window",
        critic_scope: str = "subgroup",
        decoder_input: str = "both",
        anchor_actor: bool = False,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = False,
    ) -> None:
        preset = PRESET_ALIASES.get(preset, preset)
        if preset not in PRESETS:
            raise ValueError(f"unknown preset {preset!r}; known: {sorted(PRESETS)}")
        kwargs = {**PRESETS[preset], **(features_extractor_kwargs or {})}
        super().__init__(
            observation_space,
            action_space,
            features_extractor_class,
            kwargs,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            normalize_images=False,
        )
        self.preset = preset
        self.n_critics = n_critics
        self.communication = communication
        self.gcn_layers = gcn_layers
        self.gcn_activation = gcn_activation
        self.share_features_extractor = share_features_extractor
        self.target_actor = target_actor
        self.critic_memory = critic_memory
        self.critic_observation = critic_observation
        self.critic_scope = critic_scope
        self.decoder_input = decoder_input
        self.anchor_actor = anchor_actor
        self._build(lr_schedule)

    def _build(self, lr_schedule: Schedule) -> None:
        extractor = self.features_extractor_class(self.observation_space, **self.features_extractor_kwargs)
        self.actor = SACHAActor(extractor, self.communication, self.gcn_layers, self.gcn_activation, self.decoder_input)
        self.actor_target: SACHAActor | None = None
        if self.target_actor:
            self.actor_target = copy.deepcopy(self.actor)
            self.actor_target.train(False)
            self.actor_target.requires_grad_(False)
        self.actor_anchor: SACHAActor | None = None
        if self.anchor_actor:
            self.make_anchor()
        critic_kwargs: dict[str, Any] = {
            key: self.features_extractor_kwargs[key]
            for key in ("features_dim", "channels", "residual_blocks", "num_heads", "attention_residual")
            if key in self.features_extractor_kwargs
        }
        side = cast(spaces.Box, self.observation_space["fov"]).shape[-1]
        shared = self.actor.extractor.encoder if self.share_features_extractor else None
        if self.critic_memory and not self.hidden_size:
            raise ValueError("critic_memory needs an actor with memory")
        critic_kwargs["own_hidden_size"] = self.actor.extractor.features_dim if self.critic_memory else 0
        critic_kwargs["observation"] = self.critic_observation
        critic_kwargs["scope"] = self.critic_scope
        self.critic = AgentCentredCritic(side, n_critics=self.n_critics, shared_encoder=shared, **critic_kwargs)
        self.critic_target = AgentCentredCritic(side, n_critics=self.n_critics, shared_encoder=shared, **critic_kwargs)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.train(False)
        self.actor.optimizer = self.optimizer_class(self.actor.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)  # type: ignore[call-arg]
        self.critic.optimizer = self.optimizer_class(self.critic.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)  # type: ignore[call-arg]

    @property
    def hidden_size(self) -> int:
        """Size of one row's recurrent hidden state (0: the actor keeps none)."""
        return self.actor.extractor.hidden_size

    def make_anchor(self) -> None:
        """Freeze a copy of the actor as it is now: the anchor policy of SACHA's ``anchor_coef`` (saved with the policy)."""
        self.anchor_actor = True
        self.actor_anchor = copy.deepcopy(self.actor)
        self.actor_anchor.train(False)
        self.actor_anchor.requires_grad_(False)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            lr_schedule=self._dummy_schedule,  # not needed to load the policy alone
            preset=self.preset,
            features_extractor_class=self.features_extractor_class,
            features_extractor_kwargs=self.features_extractor_kwargs,
            n_critics=self.n_critics,
            communication=self.communication,
            gcn_layers=self.gcn_layers,
            gcn_activation=self.gcn_activation,
            share_features_extractor=self.share_features_extractor,
            target_actor=self.target_actor,
            critic_memory=self.critic_memory,
            critic_observation=self.critic_observation,
            critic_scope=self.critic_scope,
            decoder_input=self.decoder_input,
            anchor_actor=self.anchor_actor,
            optimizer_class=self.optimizer_class,
            optimizer_kwargs=self.optimizer_kwargs,
        )
        return data

    def set_training_mode(self, mode: bool) -> None:
        self.actor.train(mode)
        self.critic.train(mode)
        self.training = mode

    def forward(self, obs: dict[str, th.Tensor], deterministic: bool = False) -> th.Tensor:  # type: ignore[override]
        return self._predict(obs, deterministic)

    def _predict(self, observation: Any, deterministic: bool = False) -> th.Tensor:  # type: ignore[override]
        logits, _ = self.actor(to_observation(observation, self.device), None)
        return self.select(logits, deterministic)

    @staticmethod
    def select(logits: th.Tensor, deterministic: bool | np.ndarray) -> th.Tensor:
        """The argmax (``deterministic=True``) or a sample; a (rows,) bool array chooses per row."""
        if isinstance(deterministic, np.ndarray):
            greedy = th.as_tensor(deterministic.reshape(-1), dtype=th.bool, device=logits.device)
            return th.where(greedy, logits.argmax(dim=-1), th.distributions.Categorical(logits=logits).sample())
        if deterministic:
            return logits.argmax(dim=-1)
        return th.distributions.Categorical(logits=logits).sample()

    def predict(  # type: ignore[override]
        self,
        observation: dict[str, np.ndarray],
        state: np.ndarray | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool | np.ndarray = False,
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """One action per row and the next hidden state.

        :param observation: an AgentVecEnv observation, or one POMAPFEnv observation (no communication).
        :param state: the (rows, :attr:`hidden_size`) hidden state returned by the previous call; None: zeros.
        :param episode_start: (rows,) flags of the rows whose episode starts: their hidden state is zeroed.
        :param deterministic: the argmax (True), samples (False), or a (rows,) bool array choosing per row.
        :return: the (rows,) actions and the next hidden state (None without memory). ValueError saying what differs
            when the observation does not fit the policy's observation space.
        """
        self._check(observation, state, episode_start, deterministic)
        logits, next_hidden = self._logits(observation, state, episode_start)
        return self.select(logits, deterministic).cpu().numpy(), next_hidden

    def action_logits(
        self,
        observation: dict[str, np.ndarray],
        state: np.ndarray | None = None,
        episode_start: np.ndarray | None = None,
    ) -> tuple[th.Tensor, np.ndarray | None]:
        """(rows, 5) action logits (no gradient) and the next hidden state, the arguments as in :meth:`predict`.

        The observation is checked against the policy's observation space first (:func:`check_observation`)."""
        self._check(observation, state, episode_start)
        return self._logits(observation, state, episode_start)

    def _check(self, observation: Any, state: Any, episode_start: Any, deterministic: Any = False) -> None:
        check_observation(observation, tuple(cast(spaces.Box, self.observation_space["fov"]).shape), state, episode_start,
                          self.hidden_size, deterministic)

    def _logits(self, observation: dict[str, np.ndarray], state: np.ndarray | None,
                episode_start: np.ndarray | None) -> tuple[th.Tensor, np.ndarray | None]:
        self.set_training_mode(False)
        obs = to_observation(observation, self.device)
        hidden = self._hidden(obs.fov.shape[0], state, episode_start)
        with th.no_grad():
            logits, next_hidden = self.actor(obs, hidden)
        return logits, next_hidden.cpu().numpy() if next_hidden is not None else None

    def _hidden(self, rows: int, state: np.ndarray | None, episode_start: np.ndarray | None) -> th.Tensor | None:
        """The actor's hidden state from predict's ``state``: zeros when None and on the rows of ``episode_start``."""
        if not self.hidden_size:
            return None
        if state is None:
            return th.zeros(rows, self.hidden_size, device=self.device)
        hidden = th.as_tensor(np.asarray(state), device=self.device, dtype=th.float32).reshape(rows, -1).clone()
        if episode_start is not None:
            hidden[th.as_tensor(np.asarray(episode_start, dtype=bool), device=self.device)] = 0.0
        return hidden


class AttnPolicy(SACHAPolicy):
    """SACHA: heuristic-based attention in actor and critic, no communication."""


class AttnCommPolicy(SACHAPolicy):
    """SACHA(C): SACHA with the two-layer GCN communication module (Eq. 2)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("communication", True)
        super().__init__(*args, **kwargs)
