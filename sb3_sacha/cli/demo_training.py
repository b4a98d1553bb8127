"""``sb3-sacha demo --train``: SACHA trained from scratch for a few minutes on small random maps, compared with the
greedy baseline on unseen instances, with its learning curve and the picture of an episode."""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_sacha.baselines import GreedyPolicy
from sb3_sacha.cli.options import write_or_keep
from sb3_sacha.common.callbacks import TimeLimitCallback, finished_episodes
from sb3_sacha.envs import AgentVecEnv, make_pomapf
from sb3_sacha.envs.rendering import render_ansi, render_rgb, save_image
from sb3_sacha.evaluation.rollouts import Episode, rollout

__all__ = ["PROG", "UNSEEN_INSTANCES_SEED_OFFSET", "check_training_demo", "evaluate", "save_or_keep", "training_demo"]

PROG = "sb3-sacha demo"
#: seconds of training (after learning_starts) used to measure the speed that sizes the --minutes budget
CALIBRATION_SECONDS = 20.0
#: the training demo draws the unseen instances it evaluates on with ``--seed`` + this offset
UNSEEN_INSTANCES_SEED_OFFSET = 10_000
Policy = Any  # an object with SB3's predict(obs, state, episode_start, deterministic)


def make_venv(args: argparse.Namespace, instances: int, seed: int) -> AgentVecEnv:
    """``instances`` random instances of the demo's size, density and agents, seeded."""
    kwargs = {"num_agents": args.agents, "map_size": args.size, "density": args.density, "max_episode_steps": args.max_steps}
    venv = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", **kwargs) for _ in range(instances)])
    venv.seed(seed)
    return venv


def _first_episodes(policy_for: Callable[[AgentVecEnv], Policy], venv: AgentVecEnv, deterministic: bool) -> list[Episode]:
    episodes = rollout(venv, policy_for(venv), deterministic=deterministic)
    if any(episode is None for episode in episodes):  # pragma: no cover - every episode ends by max_episode_steps
        raise RuntimeError("an episode did not end within its step limit")
    return episodes  # type: ignore[return-value]


def evaluate(policy_for: Callable[[AgentVecEnv], Policy], venv: AgentVecEnv, deterministic: bool = True) -> list[dict]:
    """Metrics of the first episode of every instance of ``venv``, played by ``policy_for(venv)``."""
    return [episode.env_metrics for episode in _first_episodes(policy_for, venv, deterministic)]


class ProgressPrinter(BaseCallback):
    """Print the training success rate of the last episodes every ``every`` seconds (counted from ``start``)."""

    def __init__(self, start: float, every: float = 30.0, curve: list[tuple[int, float]] | None = None) -> None:
        super().__init__()
        self.start, self.every = start, every
        self.successes: list[bool] = []
        self.curve = curve if curve is not None else []  # (agent-steps, success rate of the last 100 episodes)
        self._last = start

    def _on_step(self) -> bool:
        finished = [m["success"] for _, m in finished_episodes(self.locals["infos"])]
        if finished:
            self.successes.extend(finished)
            self.curve.append((self.num_timesteps, float(np.mean(self.successes[-100:]))))
        now = time.perf_counter()
        if now - self._last >= self.every:
            self._last = now
            recent = self.successes[-100:]
            rate = f"{np.mean(recent):.2f}" if recent else "-"
            print(f"  {now - self.start:5.0f} s  {self.num_timesteps:>8d} agent-steps  training success {rate}", flush=True)
        return True


class RateMeter(BaseCallback):
    """Measure learn()'s agent-steps per second once gradient steps run (after ``after`` steps); stop ``learn`` after
    ``seconds`` of measuring."""

    def __init__(self, after: int, seconds: float) -> None:
        super().__init__()
        self.after, self.seconds = after, seconds
        self.rate: float | None = None
        self._begin: tuple[float, int] | None = None

    def _on_step(self) -> bool:
        now = time.perf_counter()
        if self._begin is None:
            if self.num_timesteps >= self.after:
                self._begin = (now, self.num_timesteps)
            return True
        if now - self._begin[0] < self.seconds:
            return True
        self.rate = (self.num_timesteps - self._begin[1]) / (now - self._begin[0])
        return False


def train_sacha(args: argparse.Namespace, curve: list[tuple[int, float]] | None = None) -> Any:
    """Train for ``--timesteps``, or for ``--minutes``: the speed measured over the first gradient steps sizes the
    step budget, so that the learning-rate and entropy schedules run their course within the time."""
    from sb3_sacha.sacha import SACHA

    budget = f"{args.timesteps} agent-steps" if args.timesteps else f"{args.minutes:g} minutes"
    print(f"training SACHA on {args.instances} instances of {args.agents} agents, {args.size}x{args.size} maps, "
          f"density {args.density}, {args.max_steps} steps: {budget}", flush=True)
    model = SACHA("AttnPolicy", make_venv(args, args.instances, args.seed), seed=args.seed)
    start = time.perf_counter()
    printer = ProgressPrinter(start, curve=curve)
    if args.timesteps:
        model.learn(args.timesteps, callback=printer)
    else:
        seconds = args.minutes * 60
        meter = RateMeter(model.learning_starts, min(CALIBRATION_SECONDS, seconds / 4))
        model.learn(int(seconds * 10_000), callback=[printer, meter, TimeLimitCallback(seconds)])
        remaining = seconds - (time.perf_counter() - start)
        if meter.rate and remaining > 1:
            steps = int(meter.rate * remaining)
            print(f"  measured {meter.rate:.0f} agent-steps/s: {steps} more agent-steps", flush=True)
            model.learn(steps, callback=[printer, TimeLimitCallback(1.25 * remaining)], reset_num_timesteps=False)
    print(f"trained {model.num_timesteps} agent-steps in {time.perf_counter() - start:.0f} s", flush=True)
    if args.save:
        save_or_keep(model, args.save)
    return model


def save_or_keep(model: Any, path: str | Path) -> Path:
    """Save ``model`` to ``path``; if that fails, to a temporary file, and say where (the training is never lost).

    :param model: the trained model
    :param path: the ``--save`` zip
    :return: the file the model is in
    """
    saved = write_or_keep(PROG, "--save", Path(path), model.save) or Path(path)
    print(f"saved the model to {saved}")
    return saved


def _summary(label: str, results: list[dict]) -> str:
    success = np.mean([m["success"] for m in results])
    avg_step = np.mean([m["avg_step"] for m in results])
    collisions = np.mean([m["collisions"] / max(m["num_agents"] * m["steps"], 1) for m in results])
    return f"{label:<22} {success:>7.2f} {avg_step:>9.1f} {collisions:>11.4f}"


def save_learning_curve(path: str | Path, points: list[tuple[int, float]]) -> bool:
    """Plot the training success rate against agent-steps to ``path``; False when there is nothing to plot."""
    if not points:
        return False
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    steps, rates = zip(*points)
    figure, axes = plt.subplots(figsize=(6, 3.5))
    axes.plot(steps, rates, marker=".")
    axes.set_xlabel("agent-steps")
    axes.set_ylabel("training success rate (last 100 episodes)")
    axes.set_ylim(-0.02, 1.02)
    axes.grid(alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)
    return True


def training_demo(args: argparse.Namespace) -> list[dict[str, Any]]:
    """The training demo; returns the evaluation metrics of its policy (SACHA deterministic, or greedy)."""
    eval_seed = args.seed + UNSEEN_INSTANCES_SEED_OFFSET
    policies: dict[str, tuple[Callable[[AgentVecEnv], Policy], bool]] = {"greedy baseline": (GreedyPolicy, True)}
    curve: list[tuple[int, float]] = []
    if args.policy == "sacha":
        model = train_sacha(args, curve)
        policies = {"SACHA (deterministic)": (lambda _: model, True), "SACHA (stochastic)": (lambda _: model, False),
                    **policies}
    print(f"\nmeans over {args.episodes} unseen instances: {args.agents} agents, {args.size}x{args.size} maps, "
          f"density {args.density}, {args.max_steps} steps")
    print(f"{'policy':<22} {'success':>7} {'avg step':>9} {'collisions':>11}   (collisions per agent-step)")
    table = {}
    for label, (policy_for, deterministic) in policies.items():
        table[label] = evaluate(policy_for, make_venv(args, args.episodes, eval_seed), deterministic)
        print(_summary(label, table[label]))

    label = next(iter(policies))
    episode = _first_episodes(policies[label][0], make_venv(args, 1, eval_seed), deterministic=True)[0]
    instance, final = episode.instance, episode.paths[:, -1]
    print(f"\nfinal state of an episode of the {label} (A.. agents, a.. their goals, * agent on its goal, @ obstacle):")
    print(render_ansi(instance.grid, final, instance.goals))
    image = render_rgb(instance.grid, final, instance.goals, cell_size=args.cell_size, trails=list(episode.paths))
    kept = write_or_keep(PROG, "--out", Path(args.out), lambda target: save_image(target, image))
    print(f"\nwrote {kept or args.out} ({image.shape[1]}x{image.shape[0]} pixels)")
    if curve:
        def draw_curve(target: Path) -> None:
            save_learning_curve(target, curve)

        kept = write_or_keep(PROG, "--curve", Path(args.curve), draw_curve)
        print(f"wrote {kept or args.curve} (training success rate over agent-steps)")
    return table[label]


def check_training_demo(args: argparse.Namespace) -> None:
    """What the training demo needs, checked before it trains: its environments (one is built and reset) and
    matplotlib for the learning curve."""
    make_venv(args, 1, args.seed).reset()
    if args.policy == "sacha":
        from sb3_sacha.evaluation.report import require_matplotlib

        require_matplotlib()
