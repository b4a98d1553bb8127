"""Training speed of ``SACHA.learn()`` at library defaults, and the cost of the network presets.

    python benchmarks/train_speed.py [--steps 20000] [--policy AttnPolicy] [--kwargs '{"batch_size": 512}'] [--no-presets]
        [--threads 2]

Prints agent-steps/s and gradient steps/s of ``learn()`` on the reference task of benchmarks/learning.py (8 instances x 4
agents, 8 x 8 maps, density 0.15), the share of wall time spent in the environment and the replay buffer, and
for both presets ("compact", "paper") the parameter count and the time of one actor forward pass over 64 agents.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th
from sittings import set_threads

from sb3_sacha import SACHA, AgentVecEnv
from sb3_sacha.common.buffers import MultiAgentReplayBuffer
from sb3_sacha.envs import make_pomapf
from sb3_sacha.sacha.policies import to_observation


def reference_venv(instances: int = 8) -> AgentVecEnv:
    return AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=4, map_size=8, density=0.15, max_episode_steps=64)
                        for _ in range(instances)])


def timed(owner: Any, name: str, totals: dict[str, float]) -> None:
    """Accumulate the wall time of ``owner.name(...)`` calls into ``totals[name]``."""
    original: Callable = getattr(owner, name)

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        try:
            return original(*args, **kwargs)
        finally:
            totals[name] += time.perf_counter() - start

    setattr(owner, name, wrapper)


def learn_speed(policy: str, steps: int, share: bool = False, kwargs: dict[str, Any] | None = None) -> None:
    venv = reference_venv()
    kwargs = dict(kwargs or {})
    policy_kwargs = {"share_features_extractor": share, **kwargs.pop("policy_kwargs", {})}
    model = SACHA(policy, venv, seed=0, policy_kwargs=policy_kwargs, **kwargs)
    totals: dict[str, float] = defaultdict(float)
    timed(venv, "step_wait", totals)
    timed(model.replay_buffer, "add", totals)
    timed(model.replay_buffer, "sample", totals)
    model.learning_starts = 0
    model.learn(500)  # warm up the kernels and the allocator
    totals.clear()
    updates0 = model._n_updates
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    wall = time.perf_counter() - start
    updates = model._n_updates - updates0
    print(f"{policy}: {steps / wall:,.0f} agent-steps/s, {updates / wall:.1f} gradient steps/s "
          f"(batch {model.batch_size} rows, {venv.num_envs} rows per vector step)")
    env_share = totals["step_wait"] / wall
    buffer_share = (totals["add"] + totals["sample"]) / wall
    print(f"  environment {env_share:.1%}, replay buffer {buffer_share:.1%} (add {totals['add'] / wall:.1%}, "
          f"sample {totals['sample'] / wall:.1%}), together {env_share + buffer_share:.1%} of wall time (goal < 15%)")
    print(f"  replay buffer: {model.replay_buffer.bytes_per_transition:,.0f} bytes per agent-transition")


def preset_costs() -> None:
    venv = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=64, map_size=32, density=0.2)])
    venv.seed(0)
    obs = to_observation(venv.reset(), th.device("cpu"))
    for preset in ("compact", "paper"):
        model = SACHA("AttnPolicy", venv, policy_kwargs={"preset": preset}, buffer_size=1000)
        actor, critic = model.policy.actor, model.policy.critic
        hidden = th.zeros(64, model.policy.hidden_size)
        with th.no_grad():
            for _ in range(3):
                actor(obs, hidden)
            start = time.perf_counter()
            for _ in range(10):
                actor(obs, hidden)
            per_step = (time.perf_counter() - start) / 10
        count = sum(p.numel() for p in actor.parameters())
        critic_count = sum(p.numel() for p in critic.parameters())
        print(f"preset {preset!r}: actor {count:,} parameters, critic (twin) {critic_count:,}; actor forward for 64 agents "
              f"(192 slot maps): {per_step * 1e3:.1f} ms")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--policy", default="AttnPolicy")
    parser.add_argument("--share", action="store_true", help="critic shares the actor's encoder (detached)")
    parser.add_argument("--kwargs", type=json.loads, default={}, help="SACHA keyword arguments (JSON)")
    parser.add_argument("--no-presets", action="store_true", help="time learn() only")
    parser.add_argument("--threads", type=int, default=2, help="torch and numba threads (default: 2, the machine's cores)")
    args = parser.parse_args()
    if args.threads < 1:
        parser.error(f"--threads must be >= 1, got {args.threads}")
    set_threads(args.threads)
    np.random.seed(0)
    learn_speed(args.policy, args.steps, args.share, args.kwargs)
    if args.no_presets:
        return
    preset_costs()
    buffer = MultiAgentReplayBuffer(1_000_000, reference_venv().observation_space, reference_venv().action_space,
                                    n_envs=64, hidden_size=128)
    print(f"default buffer (1M agent-transitions, 64 rows, cpu preset memory): {buffer.nbytes / 2**30:.2f} GiB")


if __name__ == "__main__":
    main()
