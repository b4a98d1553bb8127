"""How far a curriculum's tasks are within reach: PIBT and a model, sampled and argmax, on fresh instances of each task.

    python benchmarks/curriculum_ceiling.py --model benchmarks/runs/sacha_paper_recipe/checkpoint.zip --unpromoted
    python benchmarks/curriculum_ceiling.py --tasks 2a_10x10,6a_15x15,2a_45x45 --instances 100

For each task (``NA_SxS``: N agents on S x S random maps, the density drawn from the curriculum's triangular
distribution, 256 steps, as in ``CurriculumVecEnv``) it draws ``--instances`` instances with one seed, the same for
every policy, and prints the success rate of PIBT (the centralised planner, a ceiling for the promotion threshold)
and, with ``--model``, of the model with sampled and with argmax actions. ``--unpromoted`` takes the tasks the
model's curriculum has not promoted yet (the ones that hold it at its stage) and prints their training windows.
"""

from __future__ import annotations

import argparse
from functools import partial
from pathlib import Path

import numpy as np
import torch as th

from sb3_sacha.common.curriculum import Task
from sb3_sacha.envs.registration import make_random_pomapf
from sb3_sacha.envs.vec_env import AgentVecEnv
from sb3_sacha.evaluation.policies import load_model, resolve_policy
from sb3_sacha.evaluation.rollouts import bind_policy, rollout


def task_env(task: Task, instances: int, seed: int) -> AgentVecEnv:
    """``instances`` environments of ``task`` built as ``CurriculumVecEnv`` builds them (256 steps), seeded ``seed``,
    ``seed + 1``, ..."""
    return AgentVecEnv([partial(make_random_pomapf, task.num_agents, task.map_size, None, max_episode_steps=256,
                                seed=seed + index) for index in range(instances)])


def success(policy: object, task: Task, instances: int, seed: int, deterministic: bool) -> float:
    """Success rate of ``policy`` (a baseline name or a model) on the first episode of each instance."""
    venv = task_env(task, instances, seed)
    th.manual_seed(seed)
    if isinstance(policy, str):
        policy = resolve_policy(policy, None, venv.envs[0].fov_size, venv.envs[0].num_neighbors)
    predictor, active = bind_policy(policy, venv, seed=seed)
    episodes = rollout(venv, predictor, active, deterministic)
    return float(np.mean([episode is not None and bool(episode.env_metrics["success"]) for episode in episodes]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", help="a SACHA checkpoint (its curriculum gives --unpromoted)")
    parser.add_argument("--tasks", help="comma-separated tasks NA_SxS")
    parser.add_argument("--unpromoted", action="store_true", help="the model's curriculum tasks not promoted yet")
    parser.add_argument("--instances", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.instances < 1:
        parser.error(f"--instances must be at least 1, got {args.instances}")
    try:
        tasks = [Task.from_name(name) for name in args.tasks.split(",")] if args.tasks else []
    except ValueError as error:
        parser.error(str(error))
    try:
        model = load_model(Path(args.model)) if args.model else None
    except (OSError, ValueError) as error:
        parser.error(f"--model: {error}")
    curriculum = getattr(model, "curriculum", None)
    if args.unpromoted:
        if curriculum is None:
            parser.error("--unpromoted needs a --model with a curriculum")
        tasks += [task for task in curriculum.pool if task not in curriculum.promoted and task not in tasks]
    if not tasks:
        parser.error("no tasks: give --tasks or --unpromoted")
    print("task | training window | PIBT | model sampled | model argmax")
    for task in tasks:
        window = curriculum.success_rate(task) if curriculum is not None else None
        row = [task.name, "—" if window is None else f"{window:.2f}",
               f"{success('pibt', task, args.instances, args.seed, True):.2f}"]
        if model is not None:
            row += [f"{success(model, task, args.instances, args.seed, mode):.2f}" for mode in (False, True)]
        print(" | ".join(row), flush=True)


if __name__ == "__main__":
    main()
