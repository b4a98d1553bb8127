"""SACHA's own training continued from a planner warm start, on the warm start's crowd pool, resumable in sittings.

    python benchmarks/rl_from_clone.py --clone benchmarks/runs/sacha_warm_start/checkpoint.zip \\
        --out benchmarks/runs/sacha_rl --hours 2
    python benchmarks/rl_from_clone.py --out benchmarks/runs/sacha_rl --hours 2     # resumes OUT/checkpoint.zip

The first sitting builds a SACHA model with the paper's algorithm (counterfactual actor loss, Eq. 5-6, and the
target actor of Eq. 3), copies the clone's actor into it, and measures the clone's mean action entropy on its
own (sampled) rollouts of the pool; the learned temperature then aims at that entropy, so that the policy keeps
the spread that makes the sampled clone work in crowds. The actor waits ``--actor-delay`` gradient steps while the
critic learns the clone's values, and a KL term towards the frozen clone (``anchor_coef``, linear from
``--anchor-start`` to ``--anchor-end`` over the ``--total`` agent-steps of the whole run, all sittings together)
keeps it near the clone while the critic catches up. A sitting ends at its ``--hours`` or when the run reaches
``--total``; to go on past it, raise ``--total`` (the anchor's line then stretches to the new end).

The ablations of docs/results.md change one setting of the first sitting: ``--actor-loss`` (Eq. 5-6's
counterfactual, or a named variant), ``--critic-scope`` (the agent-centred critic, or an independent one) and
``--hurl-lambda`` (Eq. 1's lambda, 1 turning the shaping off). They are written to ``OUT/run.json`` and read back by
every later sitting, which refuses a different value.

A resumed sitting may change three settings of the run, recorded in the model and the log: ``--target-entropy``
(a constant the temperature aims at from now on), ``--ent-coef-now`` (the temperature itself, which the learned
update moves slowly: about ``--learning-rate`` in log alpha per gradient step) and ``--anchor-now`` (a constant
anchor weight from now on, e.g. a floor under the line that has run its course), and two guards for a sitting
that changes what the critic sees: ``--actor-delay-now N`` (critic-only gradient steps from now on) and
``--refill ROWS`` (the policy's own rows collected into the empty replay buffer before the first gradient step;
without it SB3 trains at once on the first few vector steps). Each sitting also names its
training pool, ``--pool`` (``warm_start.POOLS``: ``crowd``, the warm start's, by default; ``warehouse``, four of its
eight instances the warehouse with 64 agents). Copy the checkpoint to a new ``--out`` folder first to keep the run
that led to it.

Every ``--checkpoint-minutes`` the model (policy, target networks, anchor, optimisers, temperature,
``num_timesteps``) goes to ``OUT/checkpoint.zip`` and one line to ``OUT/progress.csv``: wall clock, agent-steps,
gradient steps, the training success of the random-map and warehouse instances over their last episodes, the
temperature and the losses. The replay buffer is not saved; a resumed sitting refills it.
"""

from __future__ import annotations

import json
import time
from collections import deque
from functools import partial
from typing import Any

import numpy as np
import torch as th
from sittings import (
    RefillFirst,
    SittingCallback,
    append_row,
    open_sitting,
    save_checkpoint,
    sitting_heuristic_norm,
    sitting_parser,
)
from stable_baselines3.common.callbacks import CallbackList
from stable_baselines3.common.utils import LinearSchedule
from torch.nn import functional as F
from warm_start import POOLS, make_env

from sb3_sacha import SACHA
from sb3_sacha.common.callbacks import finished_episodes
from sb3_sacha.sacha.policies import CRITIC_SCOPES
from sb3_sacha.sacha.sacha import ACTOR_LOSSES, make_target_entropy_schedule

FIELDS = ("wall_s", "agent_steps", "n_updates", "random_success", "warehouse_success", "warehouse_avg_step",
          "episodes", "ent_coef", "entropy", "actor_loss", "critic_loss")


def warehouse_instances(pool: str) -> list[int]:
    """The indices of the MovingAI-map (warehouse) instances of the pool named ``pool``."""
    return [index for index, task in enumerate(POOLS[pool]) if isinstance(task[0], str)]


def clone_entropy(model: SACHA, steps: int) -> float:
    """Mean entropy (nats) of the model's action distribution over ``steps`` vector steps of its sampled rollouts."""
    venv = model.get_env()
    obs, hidden, values = venv.reset(), None, []
    for _ in range(steps):
        logits, hidden = model.policy.action_logits(obs, hidden)
        log_probs = F.log_softmax(logits, dim=-1)
        values.append(float(-(log_probs.exp() * log_probs).sum(-1).mean()))
        actions = th.distributions.Categorical(logits=logits).sample().numpy()
        obs, _, dones, _ = venv.step(actions)
        hidden = np.where(dones[:, None], 0.0, hidden).astype(np.float32) if hidden is not None else None
    return float(np.mean(values))


def build(args: Any, venv: Any) -> SACHA:
    """A paper-algorithm SACHA model holding the clone's actor (and a target actor copied from it)."""
    clone = SACHA.load(args.clone, env=venv)
    entropy = clone_entropy(clone, args.entropy_steps) if args.target_entropy is None else args.target_entropy
    origin = "measured" if args.target_entropy is None else "given, not measured"
    print(f"clone {args.clone}: {clone.pretrain_timesteps} agent-steps of warm start, target entropy {entropy:.3f} nats "
          f"({origin})", flush=True)
    policy_kwargs = {**clone.policy_kwargs, "target_actor": True, "critic_scope": args.critic_scope}
    model = SACHA(
        type(clone.policy), venv, actor_loss=args.actor_loss, policy_kwargs=policy_kwargs, seed=args.seed,
        learning_rate=args.learning_rate, buffer_size=args.buffer_size, learning_starts=2 * args.batch_size,
        batch_size=args.batch_size, train_freq=args.train_freq, gradient_steps=1, greedy_rollouts=0.0,
        ent_coef=f"auto_{args.ent_coef}", target_entropy=entropy, actor_delay=args.actor_delay,
        anchor_coef=LinearSchedule(args.anchor_start, args.anchor_end, 1.0),
    )
    missing = model.policy.load_state_dict(clone.policy.state_dict(), strict=False).missing_keys
    assert all(key.startswith("actor_target") for key in missing), missing
    model.policy.actor_target.load_state_dict(model.policy.actor.state_dict())
    model.pretrain_timesteps, model.pretrain_total = clone.pretrain_timesteps, clone.pretrain_total
    model.pretrain_settings = clone.pretrain_settings
    model.clone_entropy = entropy
    return model


#: the first sitting's settings that every later sitting keeps (OUT/run.json), with their defaults
RUN_SETTINGS = {"actor_loss": "counterfactual", "critic_scope": "subgroup", "hurl_lambda": 0.1}


def run_settings(args: Any, parser: Any) -> None:
    """Fill ``args`` with the run's :data:`RUN_SETTINGS` from ``OUT/run.json`` (written by the first sitting); a
    resumed sitting given a different value is refused before any work."""
    path = args.out / "run.json"
    recorded = json.loads(path.read_text()) if path.exists() else None
    for key, default in RUN_SETTINGS.items():
        given = getattr(args, key)
        if recorded is not None and key in recorded:
            if given is not None and given != recorded[key]:
                parser.error(f"--{key.replace('_', '-')} {given}: the run in {args.out} has {recorded[key]}")
            setattr(args, key, recorded[key])
        elif given is None:
            setattr(args, key, default)
    if not 0.0 <= args.hurl_lambda <= 1.0:
        parser.error(f"--hurl-lambda {args.hurl_lambda}: must lie in [0, 1]")
    if recorded is None and not (args.out / "checkpoint.zip").exists():
        args.out.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({key: getattr(args, key) for key in RUN_SETTINGS}, indent=1) + "\n")


def check_retune(args: Any, parser: Any) -> None:
    """Refuse, before any work, a ``--target-entropy``, ``--ent-coef-now`` or ``--anchor-now`` out of its range."""
    if args.target_entropy is not None and not np.isfinite(args.target_entropy):
        parser.error(f"--target-entropy {args.target_entropy}: must be a finite number")
    if args.ent_coef_now is not None and not (np.isfinite(args.ent_coef_now) and args.ent_coef_now > 0):
        parser.error(f"--ent-coef-now {args.ent_coef_now}: must be a positive finite number")
    if args.anchor_now is not None and not (np.isfinite(args.anchor_now) and args.anchor_now >= 0):
        parser.error(f"--anchor-now {args.anchor_now}: must be a finite number >= 0")
    for flag in ("actor_delay_now", "refill"):
        value = getattr(args, flag, None)
        if value is not None and value < 0:
            parser.error(f"--{flag.replace('_', '-')} {value}: must be an integer >= 0")


def retune(model: SACHA, args: Any) -> None:
    """Apply a resumed sitting's ``--target-entropy``, ``--ent-coef-now`` and ``--anchor-now`` to the loaded model, and
    say so."""
    if args.target_entropy is not None:
        model.target_entropy = args.target_entropy
        model.target_entropy_schedule = make_target_entropy_schedule(args.target_entropy, int(model.action_space.n))
        print(f"target entropy from now on: {args.target_entropy} nats", flush=True)
    if getattr(args, "ent_coef_now", None) is not None:
        if model.log_ent_coef is None:
            raise SystemExit(f"rl_from_clone: --ent-coef-now {args.ent_coef_now} needs a learned temperature")
        with th.no_grad():
            model.log_ent_coef.fill_(float(np.log(args.ent_coef_now)))
        print(f"temperature set to {args.ent_coef_now}", flush=True)
    if args.anchor_now is not None:
        model.anchor_coef = args.anchor_now
        print(f"anchor weight from now on: {args.anchor_now}", flush=True)
    if getattr(args, "actor_delay_now", None):
        model.actor_delay = model._n_updates + args.actor_delay_now
        print(f"critic only for the next {args.actor_delay_now} gradient steps (to {model.actor_delay})", flush=True)


class Progress(SittingCallback):
    """Checkpoint and one CSV line every ``interval_s`` seconds; per-group training success over the last episodes."""

    def __init__(self, *args: Any, instance: np.ndarray, warehouse: list[int]) -> None:
        super().__init__(*args)
        self.instance, self.warehouse = instance, warehouse
        self.success: dict[str, deque[float]] = {"random": deque(maxlen=60), "warehouse": deque(maxlen=20)}
        self.warehouse_steps: deque[float] = deque(maxlen=20)
        self.episodes = 0

    def _on_step(self) -> bool:
        for row, metrics in finished_episodes(self.locals.get("infos", ())):
            group = "warehouse" if int(self.instance[row]) in self.warehouse else "random"
            self.success[group].append(float(metrics["success"]))
            if group == "warehouse":
                self.warehouse_steps.append(float(metrics["avg_step"]))
            self.episodes += 1
        return super()._on_step()

    def checkpoint(self, now: float) -> None:
        logged = self.model.logger.name_to_value

        def mean(values: deque[float]) -> Any:
            return round(float(np.mean(values)), 3) if values else ""

        row = {
            "wall_s": self.wall(now), "agent_steps": self.model.num_timesteps, "n_updates": self.model._n_updates,
            "random_success": mean(self.success["random"]), "warehouse_success": mean(self.success["warehouse"]),
            "warehouse_avg_step": mean(self.warehouse_steps), "episodes": self.episodes,
            **{key: round(float(logged.get(f"train/{key}", float("nan"))), 4)
               for key in ("ent_coef", "entropy", "actor_loss", "critic_loss")},
        }
        save_checkpoint(self.model, self.out, row["wall_s"])
        append_row(self.out / "progress.csv", FIELDS, row)


def main() -> None:
    parser = sitting_parser(__doc__)
    parser.add_argument("--clone", help="the warm-start checkpoint to continue (first sitting only)")
    parser.add_argument("--total", type=int, default=6_000_000, help="agent-steps of the whole run (schedules)")
    parser.add_argument("--actor-delay", type=int, default=1_500, help="critic-only gradient steps first")
    parser.add_argument("--anchor-start", type=float, default=1.0)
    parser.add_argument("--anchor-end", type=float, default=0.1)
    parser.add_argument("--ent-coef", type=float, default=0.02, help="initial temperature")
    parser.add_argument("--target-entropy", type=float, default=None,
                        help="first sitting: default the clone's measured entropy; resumed: the new constant target")
    parser.add_argument("--anchor-now", type=float, default=None, help="resumed: a constant anchor weight from now on")
    parser.add_argument("--ent-coef-now", type=float, default=None, help="resumed: set the learned temperature to this")
    parser.add_argument("--actor-delay-now", type=int, default=None,
                        help="resumed: critic-only gradient steps from now on (e.g. after a change of --pool)")
    parser.add_argument("--refill", type=int, default=0,
                        help="resumed: agent rows the policy collects into the empty replay buffer before any gradient step")
    parser.add_argument("--entropy-steps", type=int, default=40)
    parser.add_argument("--learning-rate", type=float, default=1e-4)
    parser.add_argument("--batch-size", type=int, default=360, help="agent rows per gradient step")
    parser.add_argument("--train-freq", type=int, default=2, help="vector steps per gradient step")
    parser.add_argument("--buffer-size", type=int, default=1_000_000)
    parser.add_argument("--actor-loss", default=None, choices=ACTOR_LOSSES, help="first sitting (default counterfactual)")
    parser.add_argument("--critic-scope", default=None, choices=CRITIC_SCOPES, help="first sitting (default subgroup)")
    parser.add_argument("--hurl-lambda", type=float, default=None, help="Eq. 1's lambda (default 0.1; 1: no shaping)")
    parser.add_argument("--pool", default="crowd", choices=sorted(POOLS),
                        help="this sitting's training pool (warm_start.POOLS; a sitting may change it)")
    args = parser.parse_args()
    check_retune(args, parser)
    run_settings(args, parser)
    norm = sitting_heuristic_norm(None, args.out, args.clone)  # the clone's observation, kept by every sitting
    print(f"heuristic_norm {norm}", flush=True)
    checkpoint, venv, model = open_sitting(args, partial(make_env, hurl_lambda=args.hurl_lambda, pool=args.pool,
                                                         heuristic_norm=norm))
    print(f"pool {args.pool}: {len(POOLS[args.pool])} instances, {venv.num_envs} agent rows", flush=True)
    resuming = model is not None
    if model is not None:
        print(f"resuming {checkpoint} at {model.num_timesteps} agent-steps, {model._n_updates} gradient steps", flush=True)
        retune(model, args)
    elif args.clone:
        model = build(args, venv)
    else:
        parser.error("--clone is needed for the first sitting")
    wall_offset = float(getattr(model, "wall_clock_s", 0.0))
    progress = Progress(args.out, args.checkpoint_minutes * 60, time.time() + args.hours * 3600, wall_offset,
                        instance=venv.layout.row_instance, warehouse=warehouse_instances(args.pool))
    remaining = args.total - model.num_timesteps  # --total counts the whole run, so the schedules span all sittings
    if remaining <= 0:
        parser.error(f"the run has {model.num_timesteps} agent-steps, --total {args.total}: raise --total to go on")
    callback = CallbackList([RefillFirst(args.refill if resuming else 0), progress])
    model.learn(remaining, callback=callback, log_interval=10**9, reset_num_timesteps=not resuming)


if __name__ == "__main__":
    main()
