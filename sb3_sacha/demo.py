"""Demo: roll out the greedy shortest-path baseline on random maps, print the results and save the final state.

Run with ``python -m sb3_sacha.demo`` (or ``make demo``); ``--help`` lists the options.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

import numpy as np

from sb3_sacha.baselines import GreedyPolicy
from sb3_sacha.envs import POMAPFEnv, make_random_pomapf
from sb3_sacha.envs.rendering import render_ansi, render_rgb, save_image


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m sb3_sacha.demo", description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, default=4, help="number of agents")
    parser.add_argument("--size", type=int, default=10, help="side of the square random maps")
    parser.add_argument("--density", type=float, default=0.15, help="obstacle density of the maps")
    parser.add_argument("--seed", type=int, default=0, help="seed of the maps and instances")
    parser.add_argument("--max-steps", type=int, default=64, help="episode step limit")
    parser.add_argument("--episodes", type=int, default=10, help="number of episodes")
    parser.add_argument("--cell-size", type=int, default=16, help="pixels per cell in the image")
    parser.add_argument("--out", default="demo_final.png", help="PNG of the last episode's final state")
    return parser.parse_args(argv)


def run_episode(env: POMAPFEnv, policy: GreedyPolicy) -> tuple[dict[str, Any], list[np.ndarray]]:
    """One episode; returns its ``episode_metrics`` plus ``"on_goal"`` (agents on their goals at the end) and
    each agent's trail of cells, (T + 1, 2)."""
    obs, info = env.reset()
    path = [info["positions"]]
    while True:
        actions, _ = policy.predict(obs)
        obs, _, terminated, truncated, info = env.step(actions)
        path.append(info["positions"])
        if terminated or truncated:
            trails = np.stack(path, axis=1)  # (n, T + 1, 2)
            return {**info["episode_metrics"], "on_goal": int(info["on_goal"].sum())}, list(trails)


def _row(label: str, success: str, on_goal: str, avg_step: float, collisions: float) -> str:
    return f"{label:>7}  {success:>7}  {on_goal:>7}  {avg_step:>8.1f}  {collisions:>10.5g}"


def main(argv: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """Run the demo; returns the episode metrics."""
    args = parse_args(argv)
    env = make_random_pomapf(args.agents, args.size, args.density, max_episode_steps=args.max_steps, seed=args.seed)
    policy = GreedyPolicy(env)
    print(f"greedy baseline: {args.agents} agents, {args.size}x{args.size} maps, density {args.density}, "
          f"{args.max_steps} steps")
    print(f"{'episode':>7}  {'success':>7}  {'on goal':>7}  {'avg step':>8}  {'collisions':>10}")
    results, trails = [], []
    for episode in range(args.episodes):
        metrics, trails = run_episode(env, policy)
        results.append(metrics)
        print(_row(str(episode), str(metrics["success"]), f"{metrics['on_goal']}/{args.agents}", metrics["avg_step"],
                   metrics["collisions"]))
    mean = {key: float(np.mean([m[key] for m in results])) for key in ("success", "on_goal", "avg_step", "collisions")}
    print(_row("mean", f"{mean['success']:.2f}", f"{mean['on_goal']:.1f}", mean["avg_step"], mean["collisions"]))

    inst = env.instance
    print("\nfinal state of the last episode (A.. agents, a.. their goals, * agent on its goal, @ obstacle):")
    print(render_ansi(inst.grid, env.positions, inst.goals))
    image = render_rgb(inst.grid, env.positions, inst.goals, cell_size=args.cell_size, trails=trails)
    save_image(args.out, image)
    print(f"\nwrote {args.out} ({image.shape[1]}x{image.shape[0]} pixels)")
    return results


if __name__ == "__main__":
    main()
