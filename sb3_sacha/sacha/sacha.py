"""SACHA: discrete multi-agent soft actor-critic with heuristic-based attention (Lin & Ma, RA-L 2023)."""

from __future__ import annotations

import io
import math
import numbers
import pathlib
from collections.abc import Iterable
from typing import Any, ClassVar, TypeVar, cast

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.save_util import load_from_pkl, load_from_zip_file
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import (
    ConstantSchedule,
    LinearSchedule,
    configure_logger,
    polyak_update,
    update_learning_rate,
)
from torch.nn import functional as F

from sb3_sacha.common.atomic import OutputError, atomic_file
from sb3_sacha.common.buffers import MultiAgentReplayBuffer
from sb3_sacha.common.callbacks import EpisodeMetricsCallback
from sb3_sacha.common.type_aliases import (
    ROW_KEYS,
    MultiAgentObservation,
    MultiAgentReplaySamples,
    rename_legacy_observation_keys,
)
from sb3_sacha.common.validation import check_choice, is_integer
from sb3_sacha.envs.pomapf import POMAPFEnv
from sb3_sacha.envs.registration import make_mapf_vec_env
from sb3_sacha.envs.vec_env import AgentVecEnv
from sb3_sacha.sacha import losses
from sb3_sacha.sacha.imitation import DAggerSettings, Expert, behaviour_clone
from sb3_sacha.sacha.policies import (
    LEGACY_ARCHITECTURE,
    AgentCentredCritic,
    AttnCommPolicy,
    AttnPolicy,
    SACHAActor,
    SACHAPolicy,
    neighbor_action_onehot,
    with_architecture,
)

SelfSACHA = TypeVar("SelfSACHA", bound="SACHA")
ACTOR_LOSSES = ("expected", "counterfactual", "forward_kl")
ACTOR_NEIGHBOR_ACTIONS = ("replay", "policy")
#: default learning rate: linear from 3e-4 to 3e-5 over learn() (docs/algorithm.md, "Learning rate")
DEFAULT_LEARNING_RATE = LinearSchedule(3e-4, 3e-5, 1.0)
#: the ``train/`` logger keys averaged over the gradient steps of one ``train`` call
TRAIN_LOGS = ("actor_loss", "critic_loss", "ent_coef", "entropy")
#: "auto" target entropy: from START to END fractions of the uniform policy's entropy ln(5), linearly over learn()
AUTO_ENTROPY_START, AUTO_ENTROPY_END = 0.3, 0.03


def make_target_entropy_schedule(value: str | float | Schedule, n_actions: int) -> Schedule:
    """Target entropy as a function of SB3's progress_remaining (1 -> 0): a float, a callable, or "auto"."""
    if callable(value):
        return value
    if value == "auto":
        high, low = AUTO_ENTROPY_START * np.log(n_actions), AUTO_ENTROPY_END * np.log(n_actions)
        return LinearSchedule(high, low, 1.0)
    try:
        constant = float(value)
    except (TypeError, ValueError) as error:
        raise ValueError(f"target_entropy must be 'auto', a float or a schedule, got {value!r}") from error
    return ConstantSchedule(constant)


def as_agent_vec_env(env: GymEnv | str | None) -> Any:
    """Wrap a MAPF environment (or a registered id) into an :class:`AgentVecEnv`; VecEnvs pass through.

    An id goes to :func:`~sb3_sacha.envs.registration.make_mapf_vec_env` with its defaults: one instance, or for
    ``"POMAPF-Curriculum-v0"`` a :class:`~sb3_sacha.envs.curriculum_vec_env.CurriculumVecEnv` (pass a
    ``CurriculumCallback`` to ``learn`` to promote tasks). A POMAPFEnv may come wrapped as
    ``gymnasium.make("POMAPF-v0", ...)`` returns it; AgentVecEnv honours its TimeLimit and refuses other wrappers.
    """
    if env is None:
        return None
    if isinstance(env, str):
        return make_mapf_vec_env(env)
    if isinstance(getattr(env, "unwrapped", None), POMAPFEnv):  # a POMAPFEnv, or a gymnasium wrapper around one
        return AgentVecEnv([lambda: cast(gym.Env, env)])  # a VecEnv has no POMAPFEnv inside
    space = getattr(env, "observation_space", None)
    if not (isinstance(space, spaces.Dict) and set(ROW_KEYS) <= set(space.spaces)):
        raise ValueError(f"SACHA needs a MAPF environment: an AgentVecEnv, a POMAPFEnv (or gymnasium.make('POMAPF-v0', "
                         f"...)) or a registered id such as 'POMAPF-v0'; got {type(env).__name__} observing "
                         f"{_describe_space(space)}")
    return env


def _describe_space(space: Any) -> str:
    if isinstance(space, spaces.Dict):
        return f"a Dict of {', '.join(sorted(space.spaces)) or 'nothing'}"
    if isinstance(space, spaces.Space):
        return f"a {type(space).__name__} of shape {space.shape}"
    return "nothing (no observation_space)"


def same_row_observation(stored: spaces.Space, given: spaces.Space) -> bool:
    """Whether two AgentVecEnv row spaces describe the same observation: equal ``fov`` and equal keys and shapes
    (the bounds of the row indices differ between envs with different numbers of rows)."""
    if not isinstance(stored, spaces.Dict) or not isinstance(given, spaces.Dict) or set(stored.spaces) != set(given.spaces):
        return False
    if "fov" not in stored.spaces or stored["fov"] != given["fov"]:
        return False
    return all(stored[key].shape == given[key].shape and stored[key].dtype == given[key].dtype for key in stored.spaces)


def _heuristic_norm_of(env: Any) -> str | None:
    """The heuristic normalisation of a MAPF VecEnv's instances (None when it cannot tell)."""
    if env is None:
        return None
    try:
        values = env.get_attr("heuristic_norm", [0])
    except Exception:  # noqa: BLE001 - an env without the attribute records nothing
        return None
    value = values[0] if values else None
    return value if isinstance(value, str) else None


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(float(value))


def check_arguments(
    learning_rate: Any, buffer_size: Any, learning_starts: Any, batch_size: Any, tau: Any, gamma: Any, train_freq: Any,
    gradient_steps: Any, ent_coef: Any, target_entropy: Any, target_update_interval: Any, n_steps: Any,
    greedy_rollouts: Any, stats_window_size: Any,
) -> None:
    """ValueError (one line naming the argument and its value) for a SACHA argument outside its range."""

    def fail(name: str, what: str, value: Any) -> None:
        raise ValueError(f"SACHA: {name} must be {what}, got {value!r}")

    if not callable(learning_rate) and not (_is_real(learning_rate) and learning_rate > 0):
        fail("learning_rate", "a positive finite number or a schedule", learning_rate)
    for name, value, low in (("buffer_size", buffer_size, 1), ("learning_starts", learning_starts, 0),
                             ("batch_size", batch_size, 1), ("target_update_interval", target_update_interval, 1),
                             ("n_steps", n_steps, 1), ("stats_window_size", stats_window_size, 1)):
        if not is_integer(value) or value < low:
            fail(name, f"an integer >= {low}", value)
    if not is_integer(gradient_steps) or not (gradient_steps >= 1 or gradient_steps == -1):
        fail("gradient_steps", "an integer >= 1 (or -1: as many as environment steps)", gradient_steps)
    if not _is_real(tau) or not 0.0 < tau <= 1.0:
        fail("tau", "a number in (0, 1]", tau)
    if not _is_real(gamma) or not 0.0 <= gamma <= 1.0:
        fail("gamma", "a number in [0, 1]", gamma)
    if not _is_real(greedy_rollouts) or not 0.0 <= greedy_rollouts <= 1.0:
        fail("greedy_rollouts", "a number in [0, 1]", greedy_rollouts)
    frequency = train_freq[0] if isinstance(train_freq, (tuple, list)) else train_freq
    unit_ok = not isinstance(train_freq, (tuple, list)) or (len(train_freq) == 2 and train_freq[1] in ("step", "episode"))
    if not is_integer(frequency) or frequency < 1 or not unit_ok:
        fail("train_freq", "an integer >= 1 or (n, 'step' | 'episode')", train_freq)
    if isinstance(ent_coef, str):
        init = ent_coef[len("auto_"):] if ent_coef.startswith("auto_") else "1.0" if ent_coef == "auto" else None
        try:
            valid = init is not None and math.isfinite(float(init)) and float(init) > 0
        except ValueError:
            valid = False
        if not valid:
            fail("ent_coef", "a positive number, 'auto' or 'auto_<positive initial value>'", ent_coef)
    elif not _is_real(ent_coef) or ent_coef <= 0:
        fail("ent_coef", "a positive number, 'auto' or 'auto_<positive initial value>'", ent_coef)
    if not callable(target_entropy) and target_entropy != "auto" and not _is_real(target_entropy):
        fail("target_entropy", "'auto', a finite number or a schedule", target_entropy)


def with_episode_metrics(callback: MaybeCallback) -> list[BaseCallback]:
    """``callback`` (None, a callback, a callable or a list) plus an EpisodeMetricsCallback unless it has one."""
    if callback is None:
        callbacks: list[BaseCallback] = []
    elif isinstance(callback, list):
        callbacks = list(callback)
    elif isinstance(callback, BaseCallback):
        callbacks = [callback]
    else:
        callbacks = [ConvertCallback(callback)]

    def has_metrics(item: BaseCallback) -> bool:
        children = getattr(item, "callbacks", [])
        return isinstance(item, EpisodeMetricsCallback) or any(has_metrics(child) for child in children)

    if not any(has_metrics(item) for item in callbacks):
        callbacks.insert(0, EpisodeMetricsCallback())
    return callbacks


class _DumpEvery(BaseCallback):
    """Dump the logger every ``interval`` calls (the warm start's counterpart of ``log_interval``)."""

    def __init__(self, interval: int) -> None:
        super().__init__()
        self.interval = max(int(interval), 1)

    def _on_step(self) -> bool:
        if self.n_calls % self.interval == 0:
            self.logger.dump(self.model.pretrain_timesteps)  # type: ignore[attr-defined]
        return True


def _optimize(optimizer: th.optim.Optimizer, loss: th.Tensor) -> None:
    """One gradient step of ``optimizer`` on ``loss``."""
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()


class SACHA(OffPolicyAlgorithm):
    """Soft Actor-Critic with Heuristic-Based Attention (SACHA) for partially observable multi-agent path finding.

    Paper: https://doi.org/10.1109/LRA.2023.3292004 (Lin & Ma, IEEE Robotics and Automation Letters, 2023)
    Authors' code: https://github.com/Qiushi-Lin/SACHA

    Every agent is a row of an :class:`~sb3_sacha.envs.AgentVecEnv`; ``num_timesteps`` counts agent-steps. The
    replay buffer stores whole vector steps, so the agent-centred critic sees the neighbours' actions and the
    communication module whole instances of the same step. The departures from the paper and their reasons are in
    docs/algorithm.md.

    :param policy: the policy model to use: ``"AttnPolicy"`` (SACHA), ``"AttnCommPolicy"`` (SACHA(C)) or a
        :class:`~sb3_sacha.sacha.policies.SACHAPolicy` subclass
    :param env: the environment to learn from: an AgentVecEnv, a POMAPFEnv (possibly wrapped by ``gymnasium.make``)
        or a registered id such as ``"POMAPF-v0"`` (see :func:`as_agent_vec_env`)
    :param learning_rate: learning rate of the Adam optimizers of actor, critic and temperature; it can be a
        function of the current progress remaining (from 1 to 0); linear from 3e-4 to 3e-5 by default
    :param buffer_size: size of the replay buffer, in agent transitions
    :param learning_starts: how many agent-steps of random actions to collect before learning starts
    :param batch_size: minibatch size of each gradient update, in agent rows (whole vector steps are sampled)
    :param tau: the soft update coefficient ("Polyak update", between 0 and 1) of the target networks
    :param gamma: the discount factor of the TD target (Eq. 3); the environment's own ``gamma`` is the one of the
        reward shaping (Eq. 1)
    :param train_freq: update the model every ``train_freq`` steps. Alternatively pass a tuple of frequency and unit
        like ``(5, "step")`` or ``(2, "episode")``
    :param gradient_steps: how many gradient steps to do after each rollout (see ``train_freq``); ``-1`` means as many
        gradient steps as steps done in the environment during the rollout
    :param ent_coef: the entropy temperature alpha: a float, or ``"auto"`` / ``"auto_<init>"`` to learn it starting
        from ``init`` (1.0 for ``"auto"``)
    :param target_entropy: the entropy the learned temperature aims at: a float, a function of the progress
        remaining, or ``"auto"``: linear from 0.3 ln(5) to 0.03 ln(5) over ``learn()``
    :param actor_loss: ``"counterfactual"`` (the paper's Eq. 5 with the counterfactual baseline of Eq. 6),
        ``"expected"`` (discrete SAC's exact expectation, the reverse KL) or ``"forward_kl"`` (cross-entropy from the
        critic's Boltzmann policy softmax(Q/alpha))
    :param actor_samples: draws of a_i ~ pi per row in the ``"counterfactual"`` estimate of Eq. 5, averaged; 1 is
        one draw per row, as Eq. 5 is written for a sample; more draws estimate the same expectation with less variance
    :param target_update_interval: gradient steps between two Polyak updates of the target networks
    :param n_steps: length of the TD returns: 1 is Eq. 3 as written; ``n > 1`` sums the rewards of up to n steps of
        the episode before bootstrapping with gamma^n, as DHC (whose rewards the paper uses) does
    :param greedy_rollouts: fraction of the instances whose agents act by the argmax during rollouts (the others
        sample), so that the replay holds the states where the deterministic policy stalls. The first
        ``round(greedy_rollouts * instances)`` instances act greedily, so none does with fewer than 3 instances at 0.25
    :param actor_neighbor_actions: the neighbours' actions a_N(i) in the critic values the actor is trained on:
        ``"replay"`` (those stored with the experience) or ``"policy"`` (drawn from the current policy)
    :param actor_delay: gradient steps (counted by ``_n_updates``, from the model's first) during which only the
        critic and the temperature learn; the actor starts after them (beyond the paper: for continuing from a warm
        start, so that the actor does not follow a critic that does not know the clone's values yet)
    :param anchor_coef: weight of KL(pi_anchor || pi) added to the actor loss, a number or a function of the progress
        remaining; pi_anchor is a frozen copy of the actor taken when ``learn`` first runs with a positive weight
        (e.g. the warm-started clone) and saved with the policy; 0 is the paper's actor loss
    :param actor_lr_scale: the actor's learning rate as a multiple of ``learning_rate`` (critic and temperature keep
        ``learning_rate``); 1 is one rate for all, as in SB3's SAC and the paper
    :param replay_buffer_class: a :class:`~sb3_sacha.common.buffers.MultiAgentReplayBuffer` subclass (None: that
        class): the critic needs whole vector steps in a batch, which SB3's buffers do not sample
    :param replay_buffer_kwargs: keyword arguments to pass to the replay buffer on creation
    :param policy_kwargs: additional arguments to be passed to the policy on creation
        (:class:`~sb3_sacha.sacha.policies.SACHAPolicy`); the architecture options it leaves unset are recorded
        with their defaults (:func:`~sb3_sacha.sacha.policies.with_architecture`)
    :param stats_window_size: window size for the rollout logging, specifying the number of episodes to average
        the reported success rate, mean episode length, and mean reward over
    :param tensorboard_log: the log location for tensorboard (if None, no logging)
    :param verbose: verbosity level: 0 for no output, 1 for info messages (such as device or wrappers used), 2 for
        debug messages
    :param seed: seed for the pseudo random generators
    :param device: device (cpu, cuda, ...) on which the code should be run; ``"auto"`` runs it on the GPU if possible
    :param _init_setup_model: whether or not to build the network at the creation of the instance
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"AttnPolicy": AttnPolicy, "AttnCommPolicy": AttnCommPolicy}
    policy: SACHAPolicy
    policy_class: type[SACHAPolicy]
    observation_space: spaces.Dict
    action_space: spaces.Discrete
    replay_buffer: MultiAgentReplayBuffer | None  # type: ignore[assignment]
    replay_buffer_class: type[MultiAgentReplayBuffer]  # type: ignore[assignment]
    actor: SACHAActor
    actor_target: SACHAActor | None
    critic: AgentCentredCritic
    critic_target: AgentCentredCritic
    # the values of the fields a model file lacks
    n_steps: int = 1
    greedy_rollouts: float = 0.0
    actor_neighbor_actions: str = "replay"
    actor_delay: int = 0
    anchor_coef: float | Schedule = 0.0
    actor_lr_scale: float = 1.0
    actor_samples: int = 1
    pretrain_timesteps: int = 0  # agent-steps of planner warm start (pretrain)
    pretrain_total: int = 0  # agent-steps over which the warm start's expert share anneals
    pretrain_settings: dict[str, Any] | None = None
    heuristic_norm: str | None = None  # the training env's heuristic normalisation (None: not recorded)

    def __init__(
        self,
        policy: str | type[SACHAPolicy],
        env: GymEnv | str | None,
        learning_rate: float | Schedule = DEFAULT_LEARNING_RATE,
        buffer_size: int = 1_000_000,
        learning_starts: int = 2_000,
        batch_size: int = 384,
        tau: float = 0.005,
        gamma: float = 0.95,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        ent_coef: str | float = "auto_0.05",
        target_entropy: str | float = "auto",
        actor_loss: str = "counterfactual",
        actor_samples: int = 1,
        target_update_interval: int = 1,
        n_steps: int = 1,
        greedy_rollouts: float = 0.25,
        actor_neighbor_actions: str = "replay",
        actor_delay: int = 0,
        anchor_coef: float | Schedule = 0.0,
        actor_lr_scale: float = 1.0,
        replay_buffer_class: type[MultiAgentReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        check_choice("actor_loss", actor_loss, ACTOR_LOSSES)
        check_choice("actor_neighbor_actions", actor_neighbor_actions, ACTOR_NEIGHBOR_ACTIONS)
        check_arguments(learning_rate, buffer_size, learning_starts, batch_size, tau, gamma, train_freq, gradient_steps,
                        ent_coef, target_entropy, target_update_interval, n_steps, greedy_rollouts, stats_window_size)
        if not is_integer(actor_samples) or actor_samples < 1:
            raise ValueError(f"SACHA: actor_samples must be an integer >= 1, got {actor_samples!r}")
        if not is_integer(actor_delay) or actor_delay < 0:
            raise ValueError(f"SACHA: actor_delay must be an integer >= 0, got {actor_delay!r}")
        if replay_buffer_class is not None and not (isinstance(replay_buffer_class, type)
                                                    and issubclass(replay_buffer_class, MultiAgentReplayBuffer)):
            raise ValueError("SACHA: replay_buffer_class must be a MultiAgentReplayBuffer subclass (the critic needs whole "
                             f"vector steps in a batch), got {replay_buffer_class!r}")
        if not callable(anchor_coef) and not (_is_real(anchor_coef) and anchor_coef >= 0):
            raise ValueError(f"SACHA: anchor_coef must be a number >= 0 or a schedule, got {anchor_coef!r}")
        if not (_is_real(actor_lr_scale) and actor_lr_scale > 0):
            raise ValueError(f"SACHA: actor_lr_scale must be a positive finite number, got {actor_lr_scale!r}")
        super().__init__(
            policy,
            as_agent_vec_env(env),
            learning_rate,
            buffer_size,
            learning_starts,
            batch_size,
            tau,
            gamma,
            train_freq,
            gradient_steps,
            replay_buffer_class=replay_buffer_class or MultiAgentReplayBuffer,  # type: ignore[arg-type]
            replay_buffer_kwargs=replay_buffer_kwargs,
            policy_kwargs=with_architecture(policy_kwargs),
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            seed=seed,
            support_multi_env=True,
            monitor_wrapper=False,
            sde_support=False,
            supported_action_spaces=(spaces.Discrete,),
        )
        self.ent_coef = ent_coef
        self.target_entropy = target_entropy
        self.actor_loss = actor_loss
        self.actor_samples = int(actor_samples)
        self.target_update_interval = target_update_interval
        self.n_steps = n_steps  # checked by the replay buffer
        self.greedy_rollouts = float(greedy_rollouts)
        self.actor_neighbor_actions = actor_neighbor_actions
        self.actor_delay = int(actor_delay)
        self.anchor_coef = anchor_coef
        self.actor_lr_scale = float(actor_lr_scale)
        self.log_ent_coef: th.Tensor | None = None
        self.ent_coef_optimizer: th.optim.Optimizer | None = None
        self._last_hidden: np.ndarray | None = None
        self.heuristic_norm = _heuristic_norm_of(self.env)  # saved with the model, checked by load and the CLI tools
        if _init_setup_model:
            self._setup_model()

    # ------------------------------------------------------------------ setup
    def _setup_model(self) -> None:
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        self.policy = self.policy_class(self.observation_space, self.action_space, self.lr_schedule, **self.policy_kwargs)
        self.policy = self.policy.to(self.device)
        if self.replay_buffer is None:
            self.replay_buffer = self.replay_buffer_class(
                self.buffer_size, self.observation_space, self.action_space, device=self.device, n_envs=self.n_envs,
                hidden_size=self.policy.hidden_size, n_steps=self.n_steps, gamma=self.gamma, **self.replay_buffer_kwargs,
            )
        self._convert_train_freq()
        self._create_aliases()
        self.target_entropy_schedule = make_target_entropy_schedule(self.target_entropy, int(self.action_space.n))
        if isinstance(self.ent_coef, str):
            if not self.ent_coef.startswith("auto"):
                raise ValueError(f"ent_coef must be a float, 'auto' or 'auto_<init>', got {self.ent_coef!r}")
            init_value = float(self.ent_coef.split("_")[1]) if "_" in self.ent_coef else 1.0
            if init_value <= 0.0:
                raise ValueError("the initial value of ent_coef must be greater than 0")
            self.log_ent_coef = th.log(th.ones(1, device=self.device) * init_value).requires_grad_(True)
            self.ent_coef_optimizer = th.optim.Adam([self.log_ent_coef], lr=self.lr_schedule(1))
        else:
            self.ent_coef_tensor = th.tensor(float(self.ent_coef), device=self.device)

    def _create_aliases(self) -> None:
        self.actor = self.policy.actor
        self.critic = self.policy.critic
        self.critic_target = self.policy.critic_target
        self.actor_target = getattr(self.policy, "actor_target", None)

    # ------------------------------------------------------------------ rollouts with the hidden state
    def _sample_action(self, learning_starts: int, action_noise: Any = None, n_envs: int = 1) -> tuple[np.ndarray, np.ndarray]:
        hidden = self._rollout_hidden()
        last_obs = cast("dict[str, np.ndarray]", self._last_obs)  # the AgentVecEnv's row observation
        if self.num_timesteps < learning_starts:
            actions = np.random.randint(0, self.action_space.n, size=n_envs)
            # the GRU runs during warm-up too, so the first transitions store the hidden state the actor would have
            _, next_hidden = self.policy.action_logits(last_obs, hidden) if self.policy.hidden_size else (None, None)
        else:
            actions, next_hidden = self.policy.predict(last_obs, hidden, deterministic=self._greedy_rows())
        self._next_hidden = next_hidden if next_hidden is not None else hidden
        return actions, actions

    def _greedy_rows(self) -> bool | np.ndarray:
        """False, or the (rows,) mask of the rows of the first ``greedy_rollouts`` share of the instances."""
        if self.greedy_rollouts <= 0.0:
            return False
        instance = np.asarray(self.env.layout.row_instance)  # type: ignore[union-attr]
        greedy = int(round(self.greedy_rollouts * (int(instance.max()) + 1)))
        return instance < greedy if greedy else False

    def _setup_learn(self, total_timesteps: int, callback: MaybeCallback = None, reset_num_timesteps: bool = True,
                     tb_log_name: str = "run", progress_bar: bool = False) -> tuple[int, BaseCallback]:
        if reset_num_timesteps or self._last_obs is None:
            self._last_hidden = None  # SB3 resets the environment: every row starts a new episode from zeros
        if self._anchor_weight(1.0) > 0 and self.policy.actor_anchor is None:
            self.policy.make_anchor()  # the actor as it is now (e.g. the warm-started clone)
            self.policy_kwargs["anchor_actor"] = True
        return super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)

    def _anchor_weight(self, progress_remaining: float | None = None) -> float:
        progress = self._current_progress_remaining if progress_remaining is None else progress_remaining
        return float(self.anchor_coef(progress) if callable(self.anchor_coef) else self.anchor_coef)

    def _rollout_hidden(self) -> np.ndarray:
        """The (rows, hidden_size) hidden state of the rollout before ``_last_obs`` (zeros at the start)."""
        if self._last_hidden is None or self._last_hidden.shape != (self.n_envs, self.policy.hidden_size):
            self._last_hidden = np.zeros((self.n_envs, self.policy.hidden_size), dtype=np.float32)
        return self._last_hidden

    def _store_transition(self, replay_buffer: ReplayBuffer, buffer_action: np.ndarray, new_obs: Any, reward: np.ndarray,
                          dones: np.ndarray, infos: list[dict[str, Any]]) -> None:
        next_obs = {key: value.copy() for key, value in new_obs.items()}
        for row in np.flatnonzero(dones):
            terminal = infos[row].get("terminal_observation")
            if terminal is not None:
                for key in next_obs:
                    next_obs[key][row] = terminal[key]
        replay_buffer.add(self._last_obs, next_obs, buffer_action, reward, dones, infos, hidden=self._rollout_hidden())  # type: ignore
        self._last_hidden = np.where(dones[:, None], 0.0, self._next_hidden).astype(np.float32)
        self._last_obs = new_obs
        self._last_original_obs = new_obs

    # ------------------------------------------------------------------ training
    def _alpha(self) -> th.Tensor:
        """The entropy temperature alpha (without gradient)."""
        if self.log_ent_coef is not None:
            return self.log_ent_coef.detach().exp()
        return self.ent_coef_tensor

    def train(self, gradient_steps: int, batch_size: int = 384) -> None:
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)
        if self.actor_lr_scale != 1.0:
            actor_rate = self.actor_lr_scale * self.lr_schedule(self._current_progress_remaining)
            update_learning_rate(self.actor.optimizer, actor_rate)
        logs: dict[str, list[float]] = {key: [] for key in TRAIN_LOGS}
        for _ in range(gradient_steps):
            self._gradient_step(self.replay_buffer.sample(batch_size), logs)  # type: ignore[union-attr]
            self._n_updates += 1
            if self._n_updates % self.target_update_interval == 0:
                self._update_targets()
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        for key, values in logs.items():
            self.logger.record(f"train/{key}", float(np.mean(values)))
        self.logger.record("train/target_entropy", self.target_entropy_schedule(self._current_progress_remaining))

    def _gradient_step(self, data: MultiAgentReplaySamples, logs: dict[str, list[float]]) -> None:
        """One update of temperature, critic and actor on ``data``; appends the step's values to ``logs``."""
        obs, weights = data.observations, data.weights
        hidden = data.hidden if self.policy.hidden_size else None
        logits, next_hidden = self.actor(obs, hidden)
        log_probs = F.log_softmax(logits, dim=-1)
        alpha = self._alpha()  # the temperature before this step's update serves the whole step, as in SB3's SAC
        self._update_temperature(log_probs)
        # the agent's own hidden state after obs: what the critic reads with critic_memory
        own_hidden = self.actor.extractor.own_hidden(next_hidden.detach()) if next_hidden is not None else None
        target = self._td_target(data, next_hidden, alpha)
        q_values = self.critic(obs, neighbor_action_onehot(data.actions, obs), own_hidden)
        critic_loss = self._critic_loss(q_values, data.actions, target, weights)
        _optimize(self.critic.optimizer, critic_loss)
        q_pi = self._actor_q_values(obs, logits, q_values, own_hidden)
        actor_loss = self._policy_loss(q_pi, logits, log_probs, alpha, weights)
        anchor_weight = self._anchor_weight() if self.policy.actor_anchor is not None else 0.0
        if anchor_weight > 0:
            actor_loss = actor_loss + anchor_weight * self._anchor_kl(obs, hidden, log_probs, weights)
        if self._n_updates >= self.actor_delay:  # the actor waits actor_delay gradient steps for the critic
            _optimize(self.actor.optimizer, actor_loss)
        logs["actor_loss"].append(actor_loss.item())
        logs["critic_loss"].append(critic_loss.item())
        logs["ent_coef"].append(float(alpha.item()))
        logs["entropy"].append(losses.entropy(log_probs.detach()).mean().item())

    def _update_temperature(self, log_probs: th.Tensor) -> None:
        """One gradient step of log alpha on (H(pi) - target entropy) log alpha, when the temperature is learned."""
        if self.ent_coef_optimizer is None or self.log_ent_coef is None:
            return
        target_entropy = self.target_entropy_schedule(self._current_progress_remaining)
        entropy_gap = (losses.entropy(log_probs.detach()) - target_entropy).mean()
        ent_coef_loss = self.log_ent_coef * entropy_gap
        _optimize(self.ent_coef_optimizer, ent_coef_loss)

    def _td_target(self, data: MultiAgentReplaySamples, next_hidden: th.Tensor | None, alpha: th.Tensor) -> th.Tensor:
        """Eq. 3: r + gamma (1 - done) V(o'), with V(o') from the target critic and (when the policy keeps one) the
        target actor.

        :param next_hidden: the online actor's hidden state after o (None without memory): the actor's input at o'
            with one-step returns; n-step returns bootstrap from the hidden state stored before their o'.
        """
        next_obs = data.next_observations
        bootstrap_hidden = data.next_hidden if next_hidden is not None and data.next_hidden is not None else next_hidden
        with th.no_grad():
            # the paper's target actor θ̄ when the policy keeps one (hidden state input from the online actor)
            next_actor = self.actor_target if self.actor_target is not None else self.actor
            next_logits, after_next = next_actor(next_obs, bootstrap_hidden.detach() if bootstrap_hidden is not None else None)
            next_own_hidden = self.actor.extractor.own_hidden(after_next) if after_next is not None else None
            next_log_probs = F.log_softmax(next_logits, dim=-1)
            # the neighbours' next actions drawn from the current policy (rows of one step are all in the batch)
            next_actions = th.distributions.Categorical(logits=next_logits).sample()
            next_q = self.critic_target(next_obs, neighbor_action_onehot(next_actions, next_obs), next_own_hidden)
            next_value = losses.soft_state_value(next_q.min(dim=0).values, next_log_probs.exp(), next_log_probs, alpha)
            discount = data.discounts if data.discounts is not None else self.gamma
            return losses.td_target(data.rewards, data.dones, discount, next_value)

    @staticmethod
    def _critic_loss(q_values: th.Tensor, actions: th.Tensor, target: th.Tensor, weights: th.Tensor) -> th.Tensor:
        """Eq. 4 on the (n_critics, B) Q-values of the actions taken, every critic head against the same target."""
        q_taken = q_values.gather(-1, actions.view(1, -1, 1).expand(q_values.shape[0], -1, 1)).squeeze(-1)
        return losses.critic_loss(q_taken, target, weights)

    def _actor_q_values(self, obs: MultiAgentObservation, logits: th.Tensor, q_values: th.Tensor,
                        own_hidden: th.Tensor | None) -> th.Tensor:
        """(B, 5) Q-values the actor is trained on (min over the critic heads, no gradient), with the neighbours'
        actions of ``actor_neighbor_actions``: the stored ones (the critic loss's ``q_values``) or the policy's."""
        if self.actor_neighbor_actions != "policy":
            return q_values.detach().min(dim=0).values
        with th.no_grad():  # the neighbours act by the current policy, as the agent's own a_i ~ pi in Eq. 5
            current = th.distributions.Categorical(logits=logits.detach()).sample()
            return self.critic(obs, neighbor_action_onehot(current, obs), own_hidden).min(dim=0).values

    def _policy_loss(self, q_pi: th.Tensor, logits: th.Tensor, log_probs: th.Tensor, alpha: th.Tensor,
                     weights: th.Tensor) -> th.Tensor:
        """The actor loss chosen by ``actor_loss``."""
        if self.actor_loss == "expected":
            return losses.expected_actor_loss(q_pi, log_probs, alpha, weights)
        if self.actor_loss == "forward_kl":
            return losses.forward_kl_actor_loss(q_pi, log_probs, alpha, weights)
        draws = th.Size((self.actor_samples,)) if self.actor_samples > 1 else th.Size()
        sampled = th.distributions.Categorical(logits=logits.detach()).sample(draws)  # a_i ~ pi in Eq. 5
        return losses.counterfactual_actor_loss(q_pi, log_probs, sampled, alpha, weights)

    def _anchor_kl(self, obs: MultiAgentObservation, hidden: th.Tensor | None, log_probs: th.Tensor,
                   weights: th.Tensor) -> th.Tensor:
        """KL(pi_anchor || pi) of ``anchor_coef``, the frozen anchor actor reading the same hidden state."""
        with th.no_grad():
            anchor_logits, _ = self.policy.actor_anchor(obs, hidden)  # type: ignore[misc]
        return losses.anchor_kl(F.log_softmax(anchor_logits, dim=-1), log_probs, weights)

    def _update_targets(self) -> None:
        """Polyak averaging of the target critic, and of the target actor when the policy keeps one."""
        polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
        if self.actor_target is not None:
            polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)

    # ------------------------------------------------------------------ planner warm start
    def pretrain(self: SelfSACHA, total_timesteps: int, expert: str | Expert = "pibt", settings: DAggerSettings | None = None,
                 callback: BaseCallback | None = None, schedule_timesteps: int | None = None, log_interval: int = 50,
                 tb_log_name: str = "SACHA_pretrain") -> SelfSACHA:
        """Warm-start the actor by DAgger behaviour cloning of a planner (beyond the paper; docs/training.md).

        :param total_timesteps: agent-steps of the warm start; ``pretrain_timesteps`` counts them across calls.
        :param expert: ``"pibt"`` (default), ``"pibt_swap"``, ``"greedy"`` or an object with an SB3-style ``predict`` bound
            to the env.
        :param settings: a :class:`~sb3_sacha.sacha.imitation.DAggerSettings` (its defaults otherwise).
        :param callback: an SB3 callback, called once per vector step (e.g. for checkpoints).
        :param schedule_timesteps: agent-steps over which the expert's share anneals, counted from the first call.
        :param log_interval: vector steps between two dumps of the ``pretrain/`` logger keys.
        :param tb_log_name: name of the tensorboard run when ``tensorboard_log`` is set.
        """
        if not self._custom_logger:
            self._logger = configure_logger(self.verbose, self.tensorboard_log, tb_log_name, True)
        dump = _DumpEvery(log_interval)
        callbacks: list[BaseCallback] = [dump] if callback is None else [callback, dump]
        behaviour_clone(self, total_timesteps, expert, settings, CallbackList(callbacks), schedule_timesteps)
        return self

    # ------------------------------------------------------------------ SB3 plumbing
    def learn(self: SelfSACHA, total_timesteps: int, callback: MaybeCallback = None, log_interval: int = 4,
              tb_log_name: str = "SACHA", reset_num_timesteps: bool = True, progress_bar: bool = False) -> SelfSACHA:
        """SB3's ``learn``; the MAPF episode metrics (``mapf/success_rate``, ``mapf/avg_step``,
        ``mapf/collisions_per_agent_step``, ``mapf/episode_reward``) are logged unless ``callback`` already
        holds an :class:`~sb3_sacha.common.callbacks.EpisodeMetricsCallback`."""
        if not (_is_real(total_timesteps) and total_timesteps >= 0 and float(total_timesteps).is_integer()):
            raise ValueError(f"SACHA: total_timesteps must be a whole number of agent-steps >= 0, got {total_timesteps!r}")
        return super().learn(int(total_timesteps), with_episode_metrics(callback), log_interval, tb_log_name,
                             reset_num_timesteps, progress_bar)

    @classmethod
    def load(cls: type[SelfSACHA], path: str | pathlib.Path | io.BufferedIOBase, env: GymEnv | str | None = None,
             device: th.device | str = "auto", custom_objects: dict[str, Any] | None = None, print_system_info: bool = False,
             force_reset: bool = True, trusted: bool = False, **kwargs: Any) -> SelfSACHA:
        """SB3's ``load``, by default without running any code stored in the file.

        :param path: the model zip (``.zip`` is added when the path without it does not exist, as in SB3) or a file
            object.
        :param env: an environment to run the model on; it may have another number of agent rows than the training
            env (the row spaces' index bounds depend on it), as long as the observation itself (``fov``: K slots of
            L x L) is the same, and the heuristic normalisation the model records.
        :param device: device on which the code should run.
        :param custom_objects: values that replace fields of ``data`` (never read from the file), as in SB3.
        :param print_system_info: whether to print the system info of the saved model and of the current one.
        :param force_reset: force a call to ``reset()`` before training, to avoid unexpected behaviour.
        :param trusted: False (default): the safe path of :mod:`sb3_sacha.sacha.safe_load` -- the pickled fields of
            the zip's ``data`` are rebuilt from safe descriptions, never unpickled, and a field that cannot be is
            refused (:class:`~sb3_sacha.sacha.safe_load.UnsafeModelError`); the weights are read with
            ``torch.load(weights_only=True)``. True: SB3's own load, which unpickles ``data`` and so runs whatever
            code it holds: only for files you trust.
        :param kwargs: attributes set on the loaded model, as in SB3; on the safe path their fields are not read from
            the file either (rl-zoo's ``-i`` passes the config's ``learning_rate`` this way).
        :return: the loaded model.
        :raises ~sb3_sacha.sacha.safe_load.ModelFileError: for an error about the file (a ``ValueError``;
            ``ModelNotFoundError`` is also a ``FileNotFoundError``), with a one-line message naming it.
        """
        from sb3_sacha.sacha import safe_load

        source, label = safe_load.open_model(path)
        raw = safe_load.read_data(source, label)

        def reader() -> Any:
            return io.BytesIO(source.getvalue()) if isinstance(source, io.BytesIO) else source

        if trusted:
            objects = dict(custom_objects or {})
            data, _, _ = load_from_zip_file(reader(), device="cpu", custom_objects=objects)
            # a file saved before the rename of two keys (the safe path renames them in safe_load)
            stored = rename_legacy_observation_keys((data or {}).get("observation_space"))
            if "policy_kwargs" not in objects:
                objects["policy_kwargs"] = (data or {}).get("policy_kwargs")
        else:  # keyword arguments replace their fields after loading (as in SB3): those are not read from the file
            given = {key: value for key, value in kwargs.items() if key in raw}
            objects = safe_load.safe_custom_objects(raw, label, {**given, **(custom_objects or {})})
            stored = objects.get("observation_space")
        if stored is not None:
            objects["observation_space"] = stored
        policy_kwargs = objects.get("policy_kwargs", raw.get("policy_kwargs"))
        if isinstance(policy_kwargs, dict):  # an architecture option the file lacks takes LEGACY_ARCHITECTURE's value
            objects["policy_kwargs"] = with_architecture(policy_kwargs, LEGACY_ARCHITECTURE)
        trained_norm = objects.get("heuristic_norm", raw.get("heuristic_norm"))
        if env is not None:
            env = cast(GymEnv, as_agent_vec_env(env))  # an environment in, an environment out
            if stored is not None and same_row_observation(stored, env.observation_space):
                objects["observation_space"] = env.observation_space
            given_norm = _heuristic_norm_of(env)
            if trained_norm is not None and given_norm is not None and trained_norm != given_norm:
                raise ValueError(f"{label}: the model was trained with heuristic_norm={trained_norm!r}, the environment "
                                 f"uses {given_norm!r}")
        model = super().load(reader(), env=env, device=device, custom_objects=objects,
                             print_system_info=print_system_info, force_reset=force_reset, **kwargs)
        if "heuristic_norm" not in raw:  # a file without it: unknown, not checked
            model.heuristic_norm = None
        return model  # type: ignore[return-value]

    def set_env(self, env: GymEnv | str, force_reset: bool = True) -> None:
        super().set_env(as_agent_vec_env(env), force_reset)
        self._last_hidden = None

    def save(self, path: str | pathlib.Path | io.BufferedIOBase, exclude: Iterable[str] | None = None,
             include: Iterable[str] | None = None) -> None:
        """SB3's ``save``, written through a temporary file in the same folder and renamed into place.

        A save that fails or is interrupted leaves the file that was there before untouched and no partial zip; a path
        that cannot be written is an :class:`~sb3_sacha.common.atomic.OutputError` (an ``OSError``) naming it.

        :param path: the model zip (``.zip`` is added to a path without a suffix, as in SB3) or a writable file object
        :param exclude: attributes not to save, besides the default ones
        :param include: attributes to save although excluded by default
        """
        if isinstance(path, io.IOBase):
            super().save(path, exclude, include)
            return
        target = pathlib.Path(path)
        if target.suffix == "":
            target = target.with_name(f"{target.name}.zip")
        if target.is_dir():
            raise OutputError(target, "it is a folder, expected a model zip")
        with atomic_file(target) as temporary:
            super().save(temporary, exclude, include)

    def load_replay_buffer(self, path: str | pathlib.Path | io.BufferedIOBase, truncate_last_traj: bool = True) -> None:
        buffer = load_from_pkl(path, self.verbose)
        if not isinstance(buffer, MultiAgentReplayBuffer):
            raise TypeError(f"expected a MultiAgentReplayBuffer in {path}, got {type(buffer).__name__}")
        buffer.device = self.device
        self.replay_buffer = buffer  # type: ignore[assignment]

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "actor", "actor_target", "critic", "critic_target", "_last_hidden",
                "_next_hidden", "target_entropy_schedule"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts = ["policy", "actor.optimizer", "critic.optimizer"]
        if self.ent_coef_optimizer is not None:
            return [*state_dicts, "ent_coef_optimizer"], ["log_ent_coef"]
        return state_dicts, ["ent_coef_tensor"]


__all__ = ["SACHA"]
