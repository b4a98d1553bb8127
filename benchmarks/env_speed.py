"""Agent-steps per second of random play with the full observation built every step.

Configuration: 64 agents on a 32x32 map of obstacle density 0.2, 9x9 field of view, K = 3 slots; one instance
(POMAPFEnv) and 16 instances in one AgentVecEnv. Prints the figures and their ratio to the POGEMA 1.4.0 reference
for this configuration (130k agent-steps/s on a 2-core Xeon, its ``soft`` collision system; docs/benchmarks.md).

    python benchmarks/env_speed.py [--steps 2000] [--pogema]

``--pogema`` also times POGEMA itself when it is importable (install it in a separate virtualenv: it pins an
old gymnasium and numpy).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sb3_sacha.envs import AgentVecEnv, POMAPFEnv, RandomGridSampler

POGEMA_REFERENCE = 130_000.0  # agent-steps/s, POGEMA 1.4.0 on a 2-core Xeon (docs/benchmarks.md)


def make_env(seed: int, num_agents: int = 64, size: int = 32, density: float = 0.2) -> POMAPFEnv:
    rng = np.random.default_rng(seed)
    grid = RandomGridSampler(size, density)(rng)
    return POMAPFEnv(grid, num_agents=num_agents, max_episode_steps=256, seed=seed)


def time_single(steps: int) -> float:
    env = make_env(0)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 5, size=(steps, env.num_agents))
    start = time.perf_counter()
    for t in range(steps):
        _, _, terminated, truncated, _ = env.step(actions[t])
        if terminated or truncated:
            env.reset()
    return steps * env.num_agents / (time.perf_counter() - start)


def time_batched(steps: int, instances: int = 16) -> float:
    venv = AgentVecEnv([lambda seed=seed: make_env(seed) for seed in range(instances)])
    venv.seed(0)
    venv.reset()
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 5, size=(steps, venv.num_envs))
    start = time.perf_counter()
    for t in range(steps):
        venv.step(actions[t])
    return steps * venv.num_envs / (time.perf_counter() - start)


def time_pogema(steps: int) -> float | None:
    try:
        from pogema import GridConfig, pogema_v0
    except ImportError:
        return None
    env = pogema_v0(GridConfig(num_agents=64, size=32, density=0.2, obs_radius=4, collision_system="soft",
                               max_episode_steps=256, seed=0))
    env.reset()
    rng = np.random.default_rng(0)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(rng.integers(0, 5, size=64).tolist())
        if all(terminated) or all(truncated):
            env.reset()
    return steps * 64 / (time.perf_counter() - start)


def time_bfs(repeats: int = 20) -> float | None:
    """Milliseconds to compute the heuristic maps of 64 agents on warehouse-10-20-10-2-1 (needs the MovingAI map)."""
    from sb3_sacha.envs import load_map, sample_instance, shortest_path_distances

    try:
        grid = load_map("warehouse-10-20-10-2-1")
    except FileNotFoundError:
        return None
    _, goals = sample_instance(grid, 64, np.random.default_rng(0))
    shortest_path_distances(grid, goals)  # compile / warm up
    start = time.perf_counter()
    for _ in range(repeats):
        shortest_path_distances(grid, goals)
    return (time.perf_counter() - start) / repeats * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="environment steps per measurement")
    parser.add_argument("--pogema", action="store_true", help="also time POGEMA when it is installed")
    args = parser.parse_args()
    reference = POGEMA_REFERENCE
    if args.pogema:
        measured = time_pogema(args.steps)
        if measured is None:
            print("pogema is not installed; using the recorded reference")
        else:
            reference = measured
            print(f"POGEMA 1.4.0 (soft collisions, 9x9 view): {measured:,.0f} agent-steps/s")
    single = time_single(args.steps)
    batched = time_batched(max(args.steps // 4, 100))
    print(f"reference: {reference:,.0f} agent-steps/s")
    figures = (("POMAPFEnv, 1 instance x 64 agents:", single, 2), ("AgentVecEnv, 16 instances x 64 agents:", batched, 10))
    for label, value, goal in figures:
        print(f"{label:40s} {value:>11,.0f} agent-steps/s  ({value / reference:5.2f}x reference, goal >= {goal}x)")
    bfs = time_bfs()
    if bfs is None:
        print("BFS: warehouse-10-20-10-2-1 not found (set SB3_SACHA_MAPS)")
    else:
        print(f"BFS heuristic maps, 64 agents on warehouse-10-20-10-2-1: {bfs:.1f} ms (goal <= 50 ms)")


if __name__ == "__main__":
    main()
