"""Warm start from a planner: DAgger behaviour cloning of SACHA's actor (beyond the paper, see docs/training.md).

The actor is trained by cross-entropy on the expert's action at the states the *learner* visits (DAgger, Ross et
al., AISTATS 2011): at every vector step the expert (a privileged planner such as PIBT, bound to the training
environment) labels every agent row; each row then executes the expert's action with probability ``beta`` and
the learner's own action otherwise, ``beta`` annealed linearly from ``beta_start`` to ``beta_end``. Labels are
always the expert's. The labelled steps are aggregated in a :class:`~sb3_sacha.common.buffers.MultiAgentReplayBuffer`
(whole vector steps with the learner's hidden state), from which ``gradient_steps`` minibatches are drawn per step.

``DAggerSettings(labels="outcome_equivalent")`` widens a label to every action with the same outcome under the
environment's collision rules (:func:`outcome_equivalent_masks`): an agent off its goal that the expert keeps in place
behind an agent the expert also keeps in place may as well push towards its goal into that agent's cell, since the
environment cancels the move. The loss is then the log of the probability of the whole set
(:func:`set_cloning_loss`), so the actor is free to learn "follow the agent ahead": the one action right whether the
agent ahead moves away (the expert moves the follower) or stays (the expert keeps it).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any, Protocol, cast

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from torch.nn import functional as F

from sb3_sacha.common.buffers import MultiAgentReplayBuffer
from sb3_sacha.common.validation import check_choice, check_positive_int
from sb3_sacha.envs.config import ACTION_DELTAS, N_ACTIONS, STAY
from sb3_sacha.envs.view import InstanceView

if TYPE_CHECKING:
    from sb3_sacha.sacha.sacha import SACHA

__all__ = ["EXPERTS", "LABEL_RULES", "DAggerSettings", "Expert", "FrozenTeacher", "PerInstanceExpert", "ShieldedTeacher",
           "behaviour_clone", "make_expert", "outcome_equivalent_masks", "set_cloning_loss"]

#: the named experts ``SACHA.pretrain`` accepts
EXPERTS = ("pibt", "pibt_swap", "greedy")
LEARNER_ACTIONS = ("sample", "argmax")
#: what a row's label is: the expert's action, or every action with the same outcome (:func:`outcome_equivalent_masks`)
LABEL_RULES = ("expert", "outcome_equivalent")
#: the ``pretrain/`` logger keys average the last LOG_WINDOW values
LOG_WINDOW = 200


class Expert(Protocol):
    """A privileged policy bound to the training environment: one action per row for its current state."""

    def predict(self, observation: Any, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]: ...


class FrozenTeacher:
    """A DAgger expert made of a trained SACHA policy as it is: a frozen copy of it, whose own actions are the labels.

    Cloning them keeps the learner near the teacher (an anchor, beyond the paper): e.g. on the instances where a
    :class:`PerInstanceExpert` should leave the policy as it was while another expert teaches elsewhere. The copy is
    taken at construction and never trained; its GRU memory is carried from call to call and zeroed where
    ``episode_start`` is set, as ``SACHA.predict`` carries it.

    :param policy: a SACHA model or policy; the policy is copied (actor with its memory, and the rest unused).
    :param sample: sample the labels from the policy (the benchmark's default mode) rather than take its argmax,
        whatever ``deterministic`` the caller passes; their cross-entropy is then the KL to the teacher plus a constant.
    """

    def __init__(self, policy: Any, sample: bool = True) -> None:
        from sb3_sacha.sacha.policies import SACHAPolicy

        source = policy if isinstance(policy, SACHAPolicy) else getattr(policy, "policy", None)
        if not isinstance(source, SACHAPolicy):
            raise TypeError(f"{type(self).__name__} needs a SACHA model or policy, got {type(policy).__name__}")
        self.policy = copy.deepcopy(source)
        self.policy.set_training_mode(False)
        for parameter in self.policy.parameters():
            parameter.requires_grad_(False)
        self.sample = bool(sample)
        self.state: Any = None

    def predict(self, observation: Any, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """One action per row; the teacher's own memory is kept here, so ``state`` is ignored."""
        actions, self.state = self.policy.predict(observation, self.state, episode_start, deterministic=not self.sample)
        return actions, None


class ShieldedTeacher(FrozenTeacher):
    """A DAgger expert made of a trained SACHA policy: a frozen copy of it, executed through a CS-PIBT shield.

    The labels are then the shield's collision-free actions for the policy's own action distributions, so cloning them
    distils the shield into the actor (self-distillation, beyond the paper; docs/training.md). The copy is taken at
    construction and never trained; its GRU memory is carried from call to call and zeroed where ``episode_start`` is
    set, as ``SACHA.predict`` carries it.

    :param policy: a SACHA model or policy; the policy is copied (actor with its memory, and the rest unused).
    :param env: the AgentVecEnv the labels are for (the shield reads the map, goals and positions from it).
    :param shield: a name of ``sb3_sacha.evaluation.policies.SHIELDS``, e.g. ``"pibt_swap_patient_eager"``.
    :param seed: seed of the shield's tie breaks and of the first choices it samples.
    :param sample: sample each agent's first choice from the policy (the benchmark's default mode) rather than take
        its argmax, whatever ``deterministic`` the caller passes; the labels then follow the policy's distribution.
    """

    def __init__(self, policy: Any, env: Any, shield: str = "pibt_swap_patient_eager", seed: int | None = None,
                 sample: bool = True) -> None:
        from sb3_sacha.evaluation.policies import check_shield, shielded

        if shield is None:
            raise ValueError("ShieldedTeacher needs a shield")
        check_shield(shield)  # before the copy
        super().__init__(policy, sample=sample)
        self.shield = shielded(self.policy, env, shield, seed=seed)

    def predict(self, observation: Any, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """One collision-free action per row; the teacher's own memory is kept here, so ``state`` is ignored."""
        actions, self.state = self.shield.predict(observation, self.state, episode_start, deterministic=not self.sample)
        return actions, None


class PerInstanceExpert:
    """A DAgger expert that labels each instance of the environment with one of several experts (beyond the paper).

    Every expert labels every row at every step and is given back the state it returned the step before (SB3's
    ``predict`` protocol), so each keeps its own memory over whole episodes (a :class:`ShieldedTeacher` keeps its GRU
    memory itself); a row's label is that of its instance's expert. E.g. a shielded teacher on the
    generated room maps, where its own execution is the better label, and PIBT + swap on the warehouse, where the
    planner's is (``benchmarks/warm_start.py --teacher-on rooms``; docs/training.md).

    :param env: the AgentVecEnv the labels are for; its row layout must not change.
    :param experts: the experts, each with an SB3-style ``predict`` bound to ``env``.
    :param instance_expert: for each instance of ``env``, the index of its expert in ``experts``.
    """

    def __init__(self, env: Any, experts: Sequence[Expert], instance_expert: Sequence[int]) -> None:
        if not experts:
            raise ValueError("PerInstanceExpert needs at least one expert")
        for k, expert in enumerate(experts):
            if not callable(getattr(expert, "predict", None)):
                raise TypeError(f"experts[{k}] has no predict method: {type(expert).__name__}")
        choice = np.asarray(instance_expert)
        if choice.shape != (env.num_instances,) or not np.issubdtype(choice.dtype, np.integer):
            raise ValueError(f"instance_expert must hold one integer per instance of the env ({env.num_instances}), "
                             f"got {instance_expert!r}")
        if choice.min() < 0 or choice.max() >= len(experts):
            raise ValueError(f"instance_expert must index the {len(experts)} experts, got {choice.tolist()}")
        self.env = env
        self.experts = list(experts)
        self.instance_expert = choice.astype(np.int64)
        self.states: list[Any] = [None] * len(self.experts)

    def predict(self, observation: Any, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """One action per row: every expert's labels, each row taking its instance's expert's."""
        row_expert = self.instance_expert[self.env.agent_instance]
        actions: np.ndarray | None = None
        for k, expert in enumerate(self.experts):
            labels, self.states[k] = expert.predict(observation, self.states[k], episode_start, deterministic=deterministic)
            labels = np.asarray(labels)
            if actions is None:
                actions = labels.copy()
            rows = row_expert == k
            actions[rows] = labels[rows]
        assert actions is not None
        return actions, None


def make_expert(expert: str | Expert, env: Any, seed: int | None) -> Expert:
    """The expert named ``expert`` (:data:`EXPERTS`) bound to ``env``, or ``expert`` itself if it has ``predict``.

    :param expert: a name of :data:`EXPERTS` or an object with an SB3-style ``predict``.
    :param env: the AgentVecEnv a named expert is bound to.
    :param seed: the seed of a named expert's tie-breaking.
    """
    if not isinstance(expert, str):
        if not callable(getattr(expert, "predict", None)):
            raise TypeError(f"expert must be one of {EXPERTS} or have a predict method, got {type(expert).__name__}")
        return expert
    if expert in EXPERTS:
        from sb3_sacha.baselines import make_baseline

        return make_baseline(expert, env, seed=seed)
    raise ValueError(f"expert must be one of {EXPERTS} or an object with predict, got {expert!r}")


def _fraction(name: str, value: float) -> float:
    value = float(value)
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"{name} must lie in [0, 1], got {value!r}")
    return value


@dataclass(frozen=True)
class DAggerSettings:
    """Settings of the planner warm start.

    :param beta_start: probability that a row executes the expert's action at the start.
    :param beta_end: that probability at the end of the schedule (linear in the agent-steps of the pretraining).
    :param batch_size: agent rows per minibatch (whole vector steps, as the replay buffer samples them).
    :param gradient_steps: minibatches per vector step.
    :param buffer_size: capacity of the aggregated dataset in agent rows (oldest steps are overwritten).
    :param learning_rate: Adam learning rate of the actor during the warm start.
    :param learner_actions: how the learner acts on the rows the expert does not drive: ``"sample"`` or ``"argmax"``.
    :param labels: ``"expert"`` (the expert's action, cross-entropy) or ``"outcome_equivalent"`` (every action with the
        same outcome, :func:`outcome_equivalent_masks`, and :func:`set_cloning_loss`); beyond the paper either way.
    """

    beta_start: float = 1.0
    beta_end: float = 0.2
    batch_size: int = 512
    gradient_steps: int = 2
    buffer_size: int = 500_000
    learning_rate: float = 3e-4
    learner_actions: str = "sample"
    labels: str = "expert"

    def __post_init__(self) -> None:
        _fraction("beta_start", self.beta_start)
        _fraction("beta_end", self.beta_end)
        check_positive_int("batch_size", self.batch_size)
        check_positive_int("gradient_steps", self.gradient_steps)
        check_positive_int("buffer_size", self.buffer_size)
        if not float(self.learning_rate) > 0.0 or not np.isfinite(self.learning_rate):
            raise ValueError(f"learning_rate must be a positive number, got {self.learning_rate!r}")
        check_choice("learner_actions", self.learner_actions, LEARNER_ACTIONS)
        check_choice("labels", self.labels, LABEL_RULES)

    def beta(self, progress: float) -> float:
        """The expert's share at ``progress`` in [0, 1] of the schedule."""
        progress = min(max(float(progress), 0.0), 1.0)
        return self.beta_start + (self.beta_end - self.beta_start) * progress


def cloning_loss(logits: th.Tensor, labels: th.Tensor) -> tuple[th.Tensor, float]:
    """Cross-entropy of the actor's logits (B, 5) against the expert's actions (B,), and the share it matches."""
    loss = F.cross_entropy(logits, labels)
    accuracy = float((logits.detach().argmax(dim=-1) == labels).float().mean().item())
    return loss, accuracy


def set_cloning_loss(logits: th.Tensor, masks: th.Tensor) -> tuple[th.Tensor, float]:
    """Minus the log of the probability the actor's logits (B, 5) give the set of right actions of each row, and the
    share of rows whose argmax is in its set; ``masks`` (B,) holds each set as bits (action k: ``1 << k``, none empty).
    With one action per set it is :func:`cloning_loss`."""
    members = (masks.long()[:, None] >> th.arange(N_ACTIONS, device=logits.device)) & 1
    if not bool(members.any(dim=1).all()):
        raise ValueError("every row needs at least one right action")
    log_probs = F.log_softmax(logits, dim=-1)
    loss = -th.logsumexp(log_probs.masked_fill(members == 0, -th.inf), dim=-1).mean()
    best = logits.detach().argmax(dim=-1, keepdim=True)
    accuracy = float(members.gather(1, best).float().mean().item())
    return loss, accuracy


def outcome_equivalent_masks(views: Sequence[InstanceView], labels: np.ndarray) -> np.ndarray:
    """(rows,) uint8 bit sets: each row's label (``1 << label``) and the actions with the same outcome.

    The widening (the only one): an agent off its goal whose label is to stay may also move towards its goal (to a
    cell closer to it) into the cell of an agent whose label is to stay too. Under the environment's rules a move
    into a cell whose agent stays is cancelled (docs/environment.md, either ``vertex_conflicts`` rule), and the
    cancelled agent blocks only agents that would enter its own cell, which nobody does when it stays; so the joint
    outcome is the expert's. Moves away from the goal and moves of agents on their goals are never added: if the
    agent ahead does move at execution, the push becomes a real move, which must be one the agent wants.

    :param views: the instances' states the labels were computed for (:meth:`AgentVecEnv.instance_views`).
    :param labels: (rows,) the expert's actions of all rows.
    """
    labels = np.asarray(labels, dtype=np.int64).reshape(-1)
    masks = (1 << labels).astype(np.uint8)
    deltas = np.asarray(ACTION_DELTAS[:STAY])
    for view in views:
        own, positions = labels[view.rows], np.asarray(view.positions)
        stays = own == STAY
        candidates = np.flatnonzero(stays & ~view.on_goal)
        if not candidates.size:
            continue
        grid = np.asarray(view.grid)
        kept = np.zeros(grid.shape, dtype=bool)
        kept[positions[stays, 0], positions[stays, 1]] = True
        distances = np.asarray(view.distances)
        here = positions[candidates]
        distance_here = distances[candidates, here[:, 0], here[:, 1]]
        for action, delta in enumerate(deltas):
            target = here + delta
            inside = ((target >= 0) & (target < grid.shape)).all(axis=1)
            row, col = np.where(inside, target[:, 0], 0), np.where(inside, target[:, 1], 0)
            closer = distances[candidates, row, col] < distance_here
            widen = inside & kept[row, col] & closer
            masks[view.rows.start + candidates[widen]] |= np.uint8(1 << action)
    return masks


class _Cloner:
    """One DAgger run on ``model``'s environment; ``run`` advances ``model.pretrain_timesteps``."""

    def __init__(self, model: SACHA, expert: str | Expert, settings: DAggerSettings, total_timesteps: int) -> None:
        env = model.get_env()
        if env is None:
            raise ValueError("pretrain needs the model's environment: pass env= to SACHA or SACHA.load")
        self.model, self.env, self.settings = model, env, settings
        self.total_timesteps = total_timesteps
        self.expert = make_expert(expert, env, model.seed)
        self.policy = model.policy
        self.buffer = MultiAgentReplayBuffer(
            settings.buffer_size, model.observation_space, model.action_space, device=model.device, n_envs=env.num_envs,
            hidden_size=self.policy.hidden_size,
        )
        self.optimizer = model.actor.optimizer
        self.rng = np.random.default_rng(model.seed)
        self.rows = env.num_envs
        # the label sets of the buffer's steps, at the same indices (one bit per right action)
        self.masks: np.ndarray | None = None
        if settings.labels == "outcome_equivalent":
            from sb3_sacha.baselines.binding import unwrap_env

            self.unwrapped_env = unwrap_env(env, "outcome-equivalent labels")  # the sets come from its instance views
            self.masks = np.zeros((self.buffer.buffer_size, self.rows), dtype=np.uint8)

    def run(self, callback: BaseCallback | None) -> None:
        model, settings = self.model, self.settings
        for group in self.optimizer.param_groups:
            group["lr"] = settings.learning_rate
        obs = self.env.reset()
        hidden = np.zeros((self.rows, self.policy.hidden_size), dtype=np.float32)
        episode_start = np.ones(self.rows, dtype=bool)
        history: dict[str, list[float]] = {"loss": [], "accuracy": [], "success": [], "widened": []}
        if callback is not None:
            callback.on_training_start(locals(), globals())
        end = model.pretrain_timesteps + self.total_timesteps
        while model.pretrain_timesteps < end:
            beta = settings.beta(model.pretrain_timesteps / max(model.pretrain_total, 1))
            labels, _ = self.expert.predict(obs, None, episode_start, deterministic=True)
            labels = np.asarray(labels, dtype=np.int64).reshape(-1)
            if self.masks is not None:  # from the state the labels are for, before the step
                masks = outcome_equivalent_masks(self.unwrapped_env.instance_views(), labels)
                self.masks[self.buffer.pos] = masks
                history["widened"].append(float((masks != (1 << labels)).mean()))
            own, next_hidden = self.policy.predict(cast("dict[str, np.ndarray]", obs), hidden,
                                                   deterministic=settings.learner_actions == "argmax")
            actions = np.where(self.rng.random(self.rows) < beta, labels, own)
            new_obs, rewards, dones, infos = self.env.step(actions)
            self.buffer.add(cast("dict[str, np.ndarray]", obs), cast("dict[str, np.ndarray]", new_obs), labels, rewards, dones,
                            infos, hidden=hidden)
            if next_hidden is not None:
                hidden = np.where(dones[:, None], 0.0, next_hidden).astype(np.float32)
            obs, episode_start = new_obs, dones.astype(bool)
            model.pretrain_timesteps += self.rows
            finished = {id(infos[row]["episode_metrics"]): infos[row]["episode_metrics"]
                        for row in np.flatnonzero(dones) if "episode_metrics" in infos[row]}
            history["success"].extend(float(metrics["success"]) for metrics in finished.values())
            for _ in range(settings.gradient_steps):
                loss, accuracy = self._gradient_step()
                history["loss"].append(loss)
                history["accuracy"].append(accuracy)
            self._record(beta, history)
            if callback is not None:
                callback.update_locals(locals())
                if not callback.on_step():
                    break
        if callback is not None:
            callback.on_training_end()

    def _gradient_step(self) -> tuple[float, float]:
        self.policy.set_training_mode(True)
        steps = self.buffer.sample_steps(self.settings.batch_size)
        data = self.buffer._get_samples(steps)
        hidden = data.hidden if self.policy.hidden_size else None
        logits, _ = self.model.actor(data.observations, hidden)
        if self.masks is None:
            loss, accuracy = cloning_loss(logits, data.actions)
        else:
            masks = th.as_tensor(self.masks[steps].reshape(-1), device=logits.device)
            loss, accuracy = set_cloning_loss(logits, masks)
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
        if self.model.actor_target is not None:  # the target actor starts from the clone
            self.model.actor_target.load_state_dict(self.model.actor.state_dict())
        return float(loss.item()), accuracy

    def _record(self, beta: float, history: dict[str, list[float]]) -> None:
        logger = getattr(self.model, "_logger", None)
        if logger is None:
            return
        logger.record("pretrain/beta", beta)
        logger.record("pretrain/timesteps", self.model.pretrain_timesteps)
        for key in ("loss", "accuracy", "success", "widened"):  # widened: the share of rows given a set of labels
            if history[key]:
                del history[key][:-LOG_WINDOW]
                logger.record(f"pretrain/{key}", float(np.mean(history[key])))


def behaviour_clone(model: SACHA, total_timesteps: int, expert: str | Expert = "pibt", settings: DAggerSettings | None = None,
                    callback: BaseCallback | None = None, schedule_timesteps: int | None = None) -> DAggerSettings:
    """Run DAgger on ``model``'s environment for ``total_timesteps`` agent-steps (see the module docstring).

    :param model: the SACHA model whose actor learns; its ``pretrain_timesteps`` counts the agent-steps.
    :param total_timesteps: agent-steps of this call.
    :param expert: a name of :data:`EXPERTS` or an object with an SB3-style ``predict`` bound to the environment.
    :param settings: the :class:`DAggerSettings` (its defaults when None).
    :param callback: an SB3 callback, called once per vector step.
    :param schedule_timesteps: agent-steps over which ``beta`` anneals (counted from the first pretraining of the
        model, so that a run resumed from a checkpoint continues the same schedule); ``total_timesteps`` by default.
    :return: the settings used.
    """
    settings = settings or DAggerSettings()
    total_timesteps = check_positive_int("total_timesteps", total_timesteps)
    if schedule_timesteps is not None:
        model.pretrain_total = check_positive_int("schedule_timesteps", schedule_timesteps)
    elif model.pretrain_total <= model.pretrain_timesteps:
        model.pretrain_total = model.pretrain_timesteps + total_timesteps
    cloner = _Cloner(model, expert, settings, total_timesteps)
    # recorded first, so that checkpoints saved during the run carry them
    model.pretrain_settings = {**asdict(settings), "expert": expert if isinstance(expert, str) else type(expert).__name__}
    if callback is not None:
        callback.init_callback(model)  # type: ignore[arg-type]
    cloner.run(callback)
    model._last_obs = None  # the next learn() resets the environment and the hidden state
    model._last_hidden = None
    return settings
