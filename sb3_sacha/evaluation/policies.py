"""What the benchmark and the renderer run: a SACHA model zip or a scripted baseline, optionally shielded.

:func:`resolve_policy` turns ``--policy`` into a :class:`PolicySource` (checking a model's observation space
against the environment's); :meth:`PolicySource.bind` gives an object with SB3's ``predict`` bound to one
environment. A model only computes the rows of the instances still running (:class:`ActiveRowsModel`).
"""

from __future__ import annotations

import functools
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from gymnasium import spaces

from sb3_sacha.baselines import BASELINES, make_baseline
from sb3_sacha.baselines.shield import Predictor, ProbabilityFunction, ShieldedPolicy
from sb3_sacha.common.type_aliases import row_observation
from sb3_sacha.envs.config import N_ACTIONS, STAY
from sb3_sacha.envs.vec_env import row_observation_space
from sb3_sacha.pretrained import PRETRAINED, pretrained_path

if TYPE_CHECKING:
    from sb3_sacha.sacha.policies import SACHAPolicy

__all__ = [
    "SHIELDS",
    "SHIELD_SETTINGS",
    "ActiveRowsModel",
    "PolicySource",
    "Predictor",
    "baseline_names",
    "check_heuristic_norm",
    "check_observation_space",
    "check_shield",
    "execution_mode_default",
    "pomapf_row_observation",
    "resolve_policy",
    "sacha_action_probabilities",
    "sacha_probability_function",
    "shielded",
]

#: Safety layers ``--shield`` accepts, by name: ``(swap, patience, eager, leaders, leader_share)`` of their
#: :class:`~sb3_sacha.baselines.shield.ShieldedPolicy`. CS-PIBT; CS-PIBT planned with LaCAM*'s swap operation; the patient
#: CS-PIBT, in which an agent that stood still off its goal on the last step plans by distance (docs/baselines.md); the
#: patient one planned with the swap operation; the eager CS-PIBT, in which an agent off its goal waits only when no move
#: is left to it; the eager one, patient and planned with the swap operation; and the ``*_led*`` ones, in which the agent
#: of the highest PIBT priority off its goal plans by distance, as PIBT's own leader does (``pibt_led4``: the four of
#: the highest priorities; ``pibt_led4_half``: as many, but never more than half of the agents off their goals).
SHIELD_SETTINGS: dict[str, tuple[bool, int | None, bool, int, float | None]] = {
    "pibt": (False, None, False, 0, None),
    "pibt_swap": (True, None, False, 0, None),
    "pibt_patient": (False, 1, False, 0, None),
    "pibt_swap_patient": (True, 1, False, 0, None),
    "pibt_eager": (False, None, True, 0, None),
    "pibt_swap_patient_eager": (True, 1, True, 0, None),
    "pibt_led": (False, None, False, 1, None),
    "pibt_swap_patient_eager_led": (True, 1, True, 1, None),
    "pibt_led4": (False, None, False, 4, None),
    "pibt_led4_half": (False, None, False, 4, 0.5),
}
SHIELDS = tuple(SHIELD_SETTINGS)


def check_shield(shield: str | None) -> None:
    """ValueError unless ``shield`` is None or one of :data:`SHIELDS`."""
    if shield is not None and shield not in SHIELDS:
        raise ValueError(f"unknown shield {shield!r}; known: {', '.join(SHIELDS)}")


def shielded(policy: Any, env: Any, shield: str, seed: int | None = None) -> ShieldedPolicy:
    """``policy`` made collision-free by the shield named ``shield`` (:data:`SHIELDS`) on ``env``."""
    check_shield(shield)
    swap, patience, eager, leaders, leader_share = SHIELD_SETTINGS[shield]
    return ShieldedPolicy(policy, env, seed=seed, swap=swap, patience=patience, eager=eager, leaders=leaders,
                          leader_share=leader_share)


def baseline_names() -> tuple[str, ...]:
    """Names of the scripted baselines (``sb3_sacha.baselines.BASELINES``)."""
    return tuple(BASELINES)


def sacha_action_probabilities(
    policy: SACHAPolicy,
    observation: dict[str, np.ndarray],
    state: np.ndarray | None = None,
    episode_start: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """(rows, 5) action probabilities of a SACHA policy and its next hidden state, as :meth:`SACHAPolicy.predict`
    builds them.

    The hidden state ``state`` (rows, H) is zeroed where ``episode_start`` is set, and starts at zero when None.
    """
    logits, next_state = policy.action_logits(observation, state, episode_start)
    return logits.softmax(dim=-1).cpu().numpy().astype(np.float64), next_state


def sacha_probability_function(model: Any) -> ProbabilityFunction | None:
    """The action probabilities of a SACHA model's actor (``model.policy``) or of a SACHA policy, in the
    :class:`~sb3_sacha.baselines.shield.ActionProbabilityModel` form the CS-PIBT shield asks for; None for any other
    model."""
    from sb3_sacha.sacha.policies import SACHAPolicy

    policy = model if isinstance(model, SACHAPolicy) else getattr(model, "policy", None)
    if not isinstance(policy, SACHAPolicy):
        return None
    return functools.partial(sacha_action_probabilities, policy)


def _space_summary(space: spaces.Space) -> str:
    if not isinstance(space, spaces.Dict):
        return type(space).__name__
    return ", ".join(f"{key} {tuple(cast(spaces.Box, sub).shape)}" for key, sub in sorted(space.spaces.items()))


def check_observation_space(model_space: spaces.Space, fov_size: int, num_neighbors: int, source: str) -> None:
    """ValueError unless ``model_space`` has the keys, shapes and dtypes of an AgentVecEnv row with these settings.

    Bounds are not compared: they depend on the number of rows of the VecEnv the model was trained on.
    """
    expected = row_observation_space(num_neighbors, fov_size, 1, 1)
    same = isinstance(model_space, spaces.Dict) and set(model_space.spaces) == set(expected.spaces) and all(
        tuple(cast(spaces.Box, model_space[key]).shape) == tuple(cast(spaces.Box, sub).shape)
        and model_space[key].dtype == sub.dtype
        for key, sub in expected.spaces.items()
    )
    if not same:
        raise ValueError(f"{source}: the model's observation space ({_space_summary(model_space)}) does not match the "
                         f"environment's ({_space_summary(expected)}; fov_size={fov_size}, num_neighbors={num_neighbors})")


def check_heuristic_norm(model: Any, heuristic_norm: str, source: str) -> None:
    """ValueError when the model records the heuristic normalisation of its training and it is not ``heuristic_norm``.

    A model that records none (saved before it was recorded) is not checked.
    """
    trained = getattr(model, "heuristic_norm", None)
    if trained is not None and trained != heuristic_norm:
        raise ValueError(f"{source}: the model was trained with heuristic_norm={trained!r}, the environment uses "
                         f"{heuristic_norm!r} (--heuristic-norm {trained})")


def load_model(path: Path, trusted: bool = False) -> Any:
    """Load a SACHA / SACHA(C) zip on the CPU by the safe path (no pickled code runs unless ``trusted``); ValueError
    naming the file if it is not one."""
    from sb3_sacha.sacha import SACHA
    from sb3_sacha.sacha.safe_load import ModelFileError

    if not zipfile.is_zipfile(path):
        raise ValueError(f"{path}: not an SB3 model zip")
    try:
        return SACHA.load(path, device="cpu", trusted=trusted)
    except ModelFileError:
        raise
    except Exception as error:  # noqa: BLE001 - any loading failure is reported with the file name
        raise ValueError(f"{path}: cannot load a SACHA model ({type(error).__name__}: {error})") from None


def pomapf_row_observation(obs: dict[str, np.ndarray], positions: np.ndarray) -> dict[str, np.ndarray]:
    """A POMAPFEnv observation in the AgentVecEnv row layout of its single instance (rows = agents), with the agents'
    cells ``positions`` (:func:`~sb3_sacha.common.type_aliases.row_observation`, which SACHA's policy uses too)."""
    return row_observation(obs, positions)


class ActiveRowsModel:
    """A model's ``predict`` on the rows of ``active`` only (whole instances); other rows stay (action 4).

    Neighbour rows and groups are renumbered within the subset, so a communication policy sees whole instances
    as before; the hidden state ``state`` of the inactive rows is kept unchanged. ``action_probabilities`` (what the
    CS-PIBT shield asks for) is filtered the same way, inactive rows getting a certain stay.
    """

    def __init__(self, model: Any) -> None:
        self.model = model
        self.active: np.ndarray | None = None  # (rows,) bool, None = every row

    def _subset(self, observation: dict[str, np.ndarray], state: Any, episode_start: Any) -> tuple[np.ndarray, tuple]:
        assert self.active is not None  # called only when some rows are inactive
        keep = np.flatnonzero(self.active)
        local = np.full(len(observation["fov"]), -1, dtype=np.int64)
        local[keep] = np.arange(len(keep))
        sub = {key: np.asarray(value)[keep] for key, value in row_observation(observation).items()}
        neighbor_rows = sub["neighbor_rows"]
        sub["neighbor_rows"] = np.where(neighbor_rows >= 0, local[np.clip(neighbor_rows, 0, None)], -1)
        sub["instance_start"] = local[sub["instance_start"]]
        sub_state = None if state is None else np.asarray(state)[keep]
        sub_start = None if episode_start is None else np.asarray(episode_start)[keep]
        return keep, (sub, sub_state, sub_start)

    @staticmethod
    def _expand(keep: np.ndarray, values: np.ndarray, full: np.ndarray) -> np.ndarray:
        full[keep] = values
        return full

    def _state(self, keep: np.ndarray, state: Any, next_state: Any, rows: int) -> Any:
        if next_state is None:
            return None
        next_state = np.asarray(next_state)
        full = np.zeros((rows, *next_state.shape[1:]), dtype=next_state.dtype) if state is None else np.array(state)
        return self._expand(keep, next_state, full)

    def _all_active(self) -> bool:
        return self.active is None or bool(self.active.all())

    def predict(self, observation: dict[str, np.ndarray], state: np.ndarray | None = None,
                episode_start: np.ndarray | None = None, deterministic: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        if self._all_active():
            return self.model.predict(observation, state, episode_start, deterministic)
        rows = len(observation["fov"])
        keep, args = self._subset(observation, state, episode_start)
        actions, next_state = self.model.predict(*args, deterministic)
        return self._expand(keep, actions, np.full(rows, STAY, dtype=np.int64)), self._state(keep, state, next_state, rows)

    def action_probabilities(self, observation: dict[str, np.ndarray], state: np.ndarray | None = None,
                             episode_start: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """(rows, 5) action probabilities of the model (a SACHA model's actor) and its next hidden state."""
        if self._all_active():
            return sacha_action_probabilities(self.model.policy, observation, state, episode_start)
        rows = len(observation["fov"])
        keep, args = self._subset(observation, state, episode_start)
        probs, next_state = sacha_action_probabilities(self.model.policy, *args)
        full = np.zeros((rows, N_ACTIONS))
        full[:, STAY] = 1.0
        return self._expand(keep, probs, full), self._state(keep, state, next_state, rows)


@dataclass
class PolicySource:
    """A policy by name (a baseline) or by model file; :meth:`bind` attaches it to one environment."""

    spec: str
    kind: str  # "baseline" or "model"
    shield: str | None = None
    model: Any = field(default=None, repr=False)

    @property
    def label(self) -> str:
        name = Path(self.spec).stem if self.kind == "model" else self.spec
        return f"{name}+{self.shield}" if self.shield else name

    @property
    def heuristic_norm(self) -> str | None:
        """The heuristic normalisation a model records of its training; None for a baseline or a model without it."""
        if self.kind != "model":
            return None
        self.load()
        return getattr(self.model, "heuristic_norm", None)

    def settle_heuristic_norm(self, given: str | None) -> str:
        """The environment's heuristic normalisation: ``given`` when the user named one (:func:`resolve_policy` has
        checked it against the model), else the model's own, else ``"relative"``."""
        return given or self.heuristic_norm or "relative"

    def load(self) -> None:
        """Load the model (once per process)."""
        if self.kind == "model" and self.model is None:
            self.model = load_model(Path(self.spec))

    def bind(self, env: Any, seed: int | None = None) -> tuple[Predictor, ActiveRowsModel | None]:
        """(predictor bound to ``env``, the row filter of a model or None for a baseline)."""
        active: ActiveRowsModel | None = None
        if self.kind == "baseline":
            policy: Predictor = make_baseline(self.spec, env, seed=seed)
        else:
            self.load()
            active = ActiveRowsModel(self.model)
            policy = active
        if self.shield is not None:
            policy = shielded(policy, env, self.shield, seed)
        return policy, active


def execution_mode_default(source: PolicySource) -> bool:
    """The ``deterministic`` flag the tools use when the user gives none: a model samples its actions (seeded), as
    SB3's ``predict`` does; a baseline keeps its seeded deterministic rule (docs/evaluation.md, "Execution mode")."""
    return source.kind != "model"


def resolve_policy(spec: str, shield: str | None = None, fov_size: int = 9, num_neighbors: int = 3,
                   heuristic_norm: str | None = None) -> PolicySource:
    """``spec`` as a baseline name or a model file (loaded by the safe path and checked against the environment's
    ``fov_size``, ``num_neighbors`` and, when given, ``heuristic_norm``); ValueError with a one-line reason."""
    check_shield(shield)
    names = baseline_names()
    if spec in names:
        return PolicySource(spec, "baseline", shield)
    path = Path(os.path.expanduser(spec))
    if not path.is_file() and spec in PRETRAINED:
        path = pretrained_path(spec)
    if path.is_dir():
        raise ValueError(f"--policy {path}: is a folder, expected a model zip, a shipped model ({', '.join(PRETRAINED)}) "
                         f"or a baseline ({', '.join(names)})")
    if not path.is_file():
        raise ValueError(f"unknown policy {spec!r}: not a model file, a shipped model ({', '.join(PRETRAINED)}) "
                         f"or a baseline ({', '.join(names)})")
    source = PolicySource(str(path), "model", shield)
    source.load()
    check_observation_space(source.model.observation_space, fov_size, num_neighbors, str(path))
    if heuristic_norm is not None:
        check_heuristic_norm(source.model, heuristic_norm, str(path))
    return source
