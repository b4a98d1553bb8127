"""Learning check: train SACHA with library defaults on a small task, then evaluate the deterministic policy.

    python benchmarks/learning.py --task single   # 1 agent on empty 8x8 maps
    python benchmarks/learning.py --task reference --policy AttnPolicy --steps 300000   # the reference task

    python benchmarks/learning.py --task reference --load model.zip --episodes 500 [--shield]   # evaluate only
    python benchmarks/learning.py --task reference --baseline greedy --episodes 500

Prints the success rate (and average step per agent) of the deterministic and of the stochastic policy on 100
unseen instances of the same kind at every evaluation point: the learning curves of docs/benchmarks.md. Every
instance counts once (its first episode).
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np
from sittings import set_threads
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import LinearSchedule

from sb3_sacha import SACHA, AgentVecEnv
from sb3_sacha.baselines import BASELINES, ShieldedPolicy, make_baseline
from sb3_sacha.envs import make_pomapf
from sb3_sacha.evaluation.runner import rollout
from sb3_sacha.sacha.sacha import AUTO_ENTROPY_START

TASKS = {
    "single": {"num_agents": 1, "map_size": 8, "density": 0.0, "max_episode_steps": 32},
    "reference": {"num_agents": 4, "map_size": 8, "density": 0.15, "max_episode_steps": 64},
    "small": {"num_agents": 2, "map_size": 6, "density": 0.1, "max_episode_steps": 24},  # tests/test_sacha_learning.py
}


ENV_KWARGS: dict = {}


def make_venv(task: str, instances: int, seed: int) -> AgentVecEnv:
    kwargs = {**TASKS[task], **ENV_KWARGS}
    venv = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", **kwargs) for _ in range(instances)])
    venv.seed(seed)
    return venv


def evaluate(policy: Any, task: str, episodes: int = 100, seed: int = 10_000, deterministic: bool = True) -> dict[str, float]:
    """Success rate and average step per agent over the first episode of each of ``episodes`` unseen instances.

    ``policy`` is a model, or a callable that binds a policy to the evaluation env (e.g. a baseline). Every instance
    counts once, whatever its length: collecting the first ``episodes`` completions of fewer parallel instances
    instead would over-count the short (successful) episodes.
    """
    venv = make_venv(task, episodes, seed)
    if not hasattr(policy, "predict"):
        policy = policy(venv)
    results = [episode.env_metrics for episode in rollout(venv, policy, deterministic=deterministic)]
    return {"success": float(np.mean([r["success"] for r in results])),
            "avg_step": float(np.mean([r["avg_step"] for r in results]))}


class EvalCallback(BaseCallback):
    """Print deterministic and stochastic success on unseen instances every ``every`` agent-steps."""

    def __init__(self, task: str, every: int) -> None:
        super().__init__()
        self.task, self.every, self.next_eval, self.start = task, every, every, time.perf_counter()

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next_eval:
            self.next_eval += self.every
            greedy, sampled = evaluate(self.model, self.task), evaluate(self.model, self.task, deterministic=False)
            print(f"{self.num_timesteps:>8d} agent-steps  {time.perf_counter() - self.start:7.0f} s  "
                  f"deterministic {greedy['success']:.2f} ({greedy['avg_step']:.1f})  "
                  f"stochastic {sampled['success']:.2f} ({sampled['avg_step']:.1f})  "
                  f"updates {self.model._n_updates}  alpha {self.model._alpha().item():.4f}", flush=True)
        return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", choices=sorted(TASKS), default="single")
    parser.add_argument("--policy", default="AttnPolicy")
    parser.add_argument("--steps", type=int, default=30_000)
    parser.add_argument("--instances", type=int, default=8)
    parser.add_argument("--eval-every", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--kwargs", default="{}", help="JSON of extra SACHA keyword arguments")
    parser.add_argument("--save", default=None, help="save the final model to this zip")
    parser.add_argument("--entropy-end", type=float, default=None,
                        help="final target entropy as a fraction of ln(5) (default: the library's 'auto' schedule)")
    parser.add_argument("--env-kwargs", default="{}", help="JSON of extra POMAPF-v0 keyword arguments (e.g. rewards)")
    parser.add_argument("--load", default=None, help="evaluate this saved model (no training)")
    parser.add_argument("--baseline", choices=sorted(BASELINES), default=None, help="evaluate this baseline (no training)")
    parser.add_argument("--shield", action="store_true", help="evaluate --load through the CS-PIBT collision shield")
    parser.add_argument("--episodes", type=int, default=100, help="unseen instances per evaluation")
    parser.add_argument("--eval-seed", type=int, default=10_000, help="seed of the unseen instances")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (1 when another job shares the cores)")
    args = parser.parse_args()
    ENV_KWARGS.update(json.loads(args.env_kwargs))
    set_threads(args.threads)
    if args.load or args.baseline:
        if args.load:
            model = SACHA.load(args.load, device="cpu")
            subject = (lambda venv: ShieldedPolicy(model, venv, seed=args.eval_seed)) if args.shield else model
        else:
            subject = lambda venv: make_baseline(args.baseline, venv)  # noqa: E731
        for deterministic in (True, False) if args.load else (True,):
            result = evaluate(subject, args.task, args.episodes, args.eval_seed, deterministic)
            name = f"{args.load or args.baseline}{' + shield' if args.shield else ''}"
            mode = "deterministic" if deterministic else "stochastic"
            print(f"{name}: {mode} success {result['success']:.3f} (avg step {result['avg_step']:.1f}) "
                  f"on {args.episodes} instances", flush=True)
        return
    kwargs = json.loads(args.kwargs)
    if args.entropy_end is not None:
        kwargs["target_entropy"] = LinearSchedule(AUTO_ENTROPY_START * np.log(5), args.entropy_end * np.log(5), 1.0)
    model = SACHA(args.policy, make_venv(args.task, args.instances, args.seed), seed=args.seed, **kwargs)
    print(f"task={args.task} policy={args.policy} kwargs={args.kwargs} env_kwargs={args.env_kwargs}", flush=True)
    model.learn(args.steps, callback=EvalCallback(args.task, args.eval_every))
    if args.save:
        model.save(args.save)


if __name__ == "__main__":
    main()
