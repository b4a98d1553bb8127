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

import csv
import time
from pathlib import Path

import numpy as np
from sittings import SittingCallback, append_row, open_sitting, save_checkpoint, sitting_parser

from sb3_sacha import SACHA
from sb3_sacha.common.callbacks import finished_episodes
from sb3_sacha.common.curriculum import CurriculumCallback, CurriculumVecEnv

FIELDS = ("wall_s", "agent_steps", "stage", "pool", "largest_task", "train_success", "episodes")


class Curve(SittingCallback):
    """Checkpoint and one CSV line every ``interval_s`` seconds; stop at ``deadline``."""

    def __init__(self, out: Path, interval_s: float, deadline: float, wall_offset: float) -> None:
        super().__init__(out, interval_s, deadline, wall_offset)
        self.successes: list[float] = []

    def _on_step(self) -> bool:
        self.successes.extend(float(m["success"]) for _, m in finished_episodes(self.locals["infos"]))
        return super()._on_step()

    def checkpoint(self, now: float) -> None:
        curriculum = getattr(self.model, "curriculum", None)
        tasks = list(getattr(curriculum, "pool", []) or [])
        largest = max(tasks, key=lambda task: (task.num_agents, task.map_size)) if tasks else None
        row = {
            "wall_s": self.wall(now),
            "agent_steps": self.model.num_timesteps,
            "stage": getattr(curriculum, "stage", 0),
            "pool": len(tasks),
            "largest_task": f"{largest.num_agents}a_{largest.map_size}x{largest.map_size}" if largest else "",
            "train_success": round(float(np.mean(self.successes[-100:])), 4) if self.successes else "",
            "episodes": len(self.successes),
        }
        save_checkpoint(self.model, self.out, row["wall_s"])
        path = self.out / "curve.csv"
        append_row(path, FIELDS, row)
        plot(path, self.out / "curve.png")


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
    stage_axis.set_xlabel("wall-clock hours (2 CPU cores)")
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
    parser = sitting_parser(__doc__)
    parser.add_argument("--budget", type=int, default=20_000_000, help="agent-steps of the whole recipe (schedules)")
    parser.add_argument("--rows", type=int, default=72, help="agent rows shared by the curriculum's instances")
    parser.add_argument("--buffer-size", type=int, default=500_000)
    args = parser.parse_args()
    checkpoint, env, model = open_sitting(args, lambda seed: CurriculumVecEnv(num_rows=args.rows, max_episode_steps=256,
                                                                              seed=seed))
    if model is not None:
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
