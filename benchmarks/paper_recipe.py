"""The paper's recipe from scratch (Section VI-A curriculum), resumable across sittings, with its learning curve.

    python benchmarks/paper_recipe.py --out benchmarks/runs/sacha_paper_recipe --hours 2.5
    python benchmarks/paper_recipe.py --out benchmarks/runs/sacha_paper_recipe --hours 2.5   # resumes the checkpoint

SACHA with the library defaults on ``CurriculumVecEnv`` + ``CurriculumCallback``: 2 agents on 10 x 10 maps upward
until 72 agents or maps beyond 100 x 100, densities from the triangular distribution (docs/training.md). Every
``--checkpoint-minutes`` the model (policy, optimisers, temperature, curriculum stage, ``num_timesteps``; no replay
buffer, which refills after a resume) goes to ``OUT/checkpoint.zip``, and one line to ``OUT/curve.csv``: wall-clock
seconds over all sittings, agent-steps, curriculum stage, pool size, the largest task, the training success rate of
the last 100 episodes. ``OUT/curve.png`` plots it. The run is the "SACHA, paper's recipe" row of docs/results.md.
"""

from __future__ import annotations

import argparse
import csv
import os
import time
from pathlib import Path

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from sb3_sacha import SACHA
from sb3_sacha.common.callbacks import finished_episodes
from sb3_sacha.common.curriculum import CurriculumCallback, CurriculumVecEnv

FIELDS = ("wall_s", "agent_steps", "stage", "pool", "largest_task", "train_success", "episodes")


class Curve(BaseCallback):
    """Checkpoint and one CSV line every ``interval_s`` seconds; stop at ``deadline``."""

    def __init__(self, out: Path, interval_s: float, deadline: float, wall_offset: float) -> None:
        super().__init__()
        self.out, self.interval_s, self.deadline, self.wall_offset = out, interval_s, deadline, wall_offset
        self.started = self.last = time.time()
        self.successes: list[float] = []

    def _on_step(self) -> bool:
        self.successes.extend(float(m["success"]) for _, m in finished_episodes(self.locals["infos"]))
        now = time.time()
        done = now >= self.deadline
        if now - self.last >= self.interval_s or done:
            self.checkpoint(now)
        return not done

    def checkpoint(self, now: float) -> None:
        self.last = now
        curriculum = getattr(self.model, "curriculum", None)
        tasks = list(getattr(curriculum, "pool", []) or [])
        largest = max(tasks, key=lambda task: (task.num_agents, task.map_size)) if tasks else None
        row = {
            "wall_s": round(self.wall_offset + now - self.started, 1),
            "agent_steps": self.model.num_timesteps,
            "stage": getattr(curriculum, "stage", 0),
            "pool": len(tasks),
            "largest_task": f"{largest.num_agents}a_{largest.map_size}x{largest.map_size}" if largest else "",
            "train_success": round(float(np.mean(self.successes[-100:])), 4) if self.successes else "",
            "episodes": len(self.successes),
        }
        self.model.wall_clock_s = row["wall_s"]  # type: ignore[attr-defined]
        tmp = self.out / "checkpoint.tmp.zip"
        self.model.save(tmp)
        os.replace(tmp, self.out / "checkpoint.zip")
        path = self.out / "curve.csv"
        new = not path.exists()
        with path.open("a", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=FIELDS)
            if new:
                writer.writeheader()
            writer.writerow(row)
        plot(path, self.out / "curve.png")
        print(" ".join(f"{key}={value}" for key, value in row.items()), flush=True)


def plot(csv_path: Path, png_path: Path) -> None:
    """Stage and training success against wall-clock hours (agent-steps on the top axis)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        from matplotlib import pyplot as plt
    except ImportError:  # pragma: no cover - the render extra
        return
    with csv_path.open() as handle:
        rows = list(csv.DictReader(handle))
    hours = [float(r["wall_s"]) / 3600 for r in rows]
    figure, stage_axis = plt.subplots(figsize=(7, 3.5))
    stage_axis.step(hours, [int(r["stage"]) for r in rows], where="post", color="tab:blue")
    stage_axis.set_xlabel("wall-clock hours (2-core Xeon)")
    stage_axis.set_ylabel("curriculum stage", color="tab:blue")
    success_axis = stage_axis.twinx()
    success_axis.plot(hours, [float(r["train_success"] or "nan") for r in rows], color="tab:orange", marker=".")
    success_axis.set_ylabel("training success (last 100)", color="tab:orange")
    success_axis.set_ylim(-0.02, 1.02)
    stage_axis.set_title(f"SACHA, paper's recipe: {int(rows[-1]['agent_steps']):,} agent-steps")
    figure.tight_layout()
    figure.savefig(png_path, dpi=100)
    plt.close(figure)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--policy", default="AttnPolicy", choices=("AttnPolicy", "AttnCommPolicy"))
    parser.add_argument("--hours", type=float, default=2.5, help="wall-clock budget of this sitting")
    parser.add_argument("--budget", type=int, default=20_000_000, help="agent-steps of the whole recipe (schedules)")
    parser.add_argument("--rows", type=int, default=72, help="agent rows shared by the curriculum's instances")
    parser.add_argument("--buffer-size", type=int, default=500_000)
    parser.add_argument("--checkpoint-minutes", type=float, default=10.0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    args.out.mkdir(parents=True, exist_ok=True)
    checkpoint = args.out / "checkpoint.zip"
    env = CurriculumVecEnv(num_rows=args.rows, max_episode_steps=256, seed=args.seed)
    if checkpoint.exists():
        model = SACHA.load(checkpoint, env=env)
        print(f"resuming {checkpoint} at {model.num_timesteps} agent-steps, {model.curriculum}", flush=True)
    else:
        model = SACHA(args.policy, env, buffer_size=args.buffer_size, seed=args.seed)
    curve = Curve(args.out, args.checkpoint_minutes * 60, time.time() + args.hours * 3600,
                  float(getattr(model, "wall_clock_s", 0.0)))
    remaining = max(args.budget - model.num_timesteps, env.num_envs)
    model.learn(remaining, callback=[CurriculumCallback(verbose=1), curve], reset_num_timesteps=not checkpoint.exists(),
                tb_log_name="paper_recipe")


if __name__ == "__main__":
    main()
