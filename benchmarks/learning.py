"""Learning check: train SACHA with library defaults on a small task, then evaluate the deterministic policy.

    python benchmarks/learning.py --task single   # 1 agent on empty 8x8 maps
    python benchmarks/learning.py --task reference --policy AttnPolicy --steps 300000   # issue #3's reference task

Prints the success rate on unseen instances of the same kind at every evaluation point (a learning curve).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch as th

from sb3_sacha import SACHA, AgentVecEnv
from sb3_sacha.envs import make_pomapf

TASKS = {
    "single": {"num_agents": 1, "map_size": 8, "density": 0.0, "max_episode_steps": 32},
    "reference": {"num_agents": 4, "map_size": 8, "density": 0.15, "max_episode_steps": 64},
}


def make_venv(task: str, instances: int, seed: int) -> AgentVecEnv:
    kwargs = TASKS[task]
    venv = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", **kwargs) for _ in range(instances)])
    venv.seed(seed)
    return venv


def evaluate(model: SACHA, task: str, episodes: int = 100, seed: int = 10_000) -> dict[str, float]:
    """Success rate and average step per agent of the deterministic policy on ``episodes`` unseen instances."""
    venv = make_venv(task, 20, seed)
    obs = venv.reset()
    state, starts = None, np.ones(venv.num_envs, dtype=bool)
    results: list[dict] = []
    while len(results) < episodes:
        actions, state = model.predict(obs, state, starts, deterministic=True)
        obs, _, dones, infos = venv.step(actions)
        starts = dones
        for row in np.flatnonzero(dones):
            if row == venv.env_row_starts[venv.agent_instance[row]]:  # one record per instance
                results.append(infos[row]["episode_metrics"])
    results = results[:episodes]
    return {"success": float(np.mean([r["success"] for r in results])), "avg_step": float(np.mean([r["avg_step"] for r in results]))}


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
    args = parser.parse_args()
    th.set_num_threads(2)
    model = SACHA(args.policy, make_venv(args.task, args.instances, args.seed), seed=args.seed, **json.loads(args.kwargs))
    start, done = time.perf_counter(), 0
    print(f"task={args.task} policy={args.policy} kwargs={args.kwargs}", flush=True)
    while done < args.steps:
        chunk = min(args.eval_every, args.steps - done)
        model.learn(chunk, reset_num_timesteps=False)
        done += chunk
        metrics = evaluate(model, args.task)
        elapsed = time.perf_counter() - start
        print(f"{done:>8d} agent-steps  {elapsed:7.0f} s  success {metrics['success']:.2f}  avg_step {metrics['avg_step']:.1f}"
              f"  updates {model._n_updates}", flush=True)
    if args.save:
        model.save(args.save)


if __name__ == "__main__":
    main()
