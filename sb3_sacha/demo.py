"""``sb3-sacha demo``: a shipped, trained SACHA model plans for a MovingAI map, beside PIBT and the greedy baseline.

``sb3-sacha demo`` (or ``make demo``, ``python -m sb3_sacha.demo``) loads the shipped ``sacha`` model, runs it on a
few of the shipped scenarios of den312d with 16 agents (none of which it saw in training), alone and with the
CS-PIBT shield, beside PIBT and the greedy baseline; it prints one row per policy (success rate, average step per
agent, collisions per agent-step) and writes a GIF of one SACHA episode. No training; well under 3 minutes on 2 cores.

``sb3-sacha demo --train`` (``make train-demo``) trains SACHA from scratch for a few minutes on small random maps
instead, compares it with the greedy baseline on unseen instances, and draws the learning curve and an episode.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_sacha.baselines import GreedyPolicy
from sb3_sacha.cli import OneLineParser
from sb3_sacha.common.atomic import check_writable, keep_in_temp
from sb3_sacha.common.callbacks import TimeLimitCallback, finished_episodes
from sb3_sacha.envs import AgentVecEnv, make_pomapf
from sb3_sacha.envs.maps import MAPS_PATH_ENV, find_scen_files, load_map, read_scen, resolve_data_file
from sb3_sacha.envs.pomapf import POMAPFEnv
from sb3_sacha.envs.rendering import render_ansi, render_rgb, save_image
from sb3_sacha.evaluation.paper import paper_max_steps
from sb3_sacha.evaluation.policies import resolve_policy
from sb3_sacha.evaluation.runner import Setting, check_settings, run_setting

#: seconds of training (after learning_starts) used to measure the speed that sizes the --minutes budget
CALIBRATION_SECONDS = 20.0
#: the training demo draws the unseen instances it evaluates on with ``--seed`` + this offset
UNSEEN_INSTANCES_SEED_OFFSET = 10_000
#: rows of the planning demo: label -> (policy, shield)
DEMO_POLICIES: dict[str, tuple[str | None, str | None]] = {
    "SACHA": (None, None),  # None: the --model
    "SACHA + shield": (None, "pibt"),
    "PIBT": ("pibt", None),
    "greedy": ("greedy", None),
}
Policy = Any  # an object with SB3's predict(obs, state, episode_start, deterministic)
EXIT_BAD_INPUT = 2


def _positive(parser: argparse.ArgumentParser, args: argparse.Namespace, names: Sequence[str]) -> None:
    for name in names:
        value = getattr(args, name)
        if value is not None and value < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1, got {value}")


def _check_writable(parser: argparse.ArgumentParser, option: str, path: Path) -> None:
    """Exit with a usage error now, not after the training, when ``path`` cannot be written."""
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.exists():
        parser.error(f"{option} {path}: the folder {parent} does not exist")
    try:
        check_writable(path, option)
    except ValueError as error:
        parser.error(str(error))


def _save_or_keep_picture(path: str, write: Callable[[Path], None], what: str) -> str:
    """``write(path)``; if that fails, into a temporary file whose name is printed. The name written."""
    try:
        write(Path(path))
        return path
    except OSError as error:
        kept = keep_in_temp(write, path, prefix="sb3-sacha-demo-")
        print(f"could not write {path} ({error.strerror or error}); the {what} is saved in {kept}")
        return str(kept)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = OneLineParser(prog="sb3-sacha demo", description=__doc__.splitlines()[0])
    parser.add_argument("--train", action="store_true", help="train SACHA from scratch on small maps instead (minutes)")
    plan = parser.add_argument_group("planning demo (the default)")
    plan.add_argument("--model", default="sacha", help="a shipped model name (sacha, sacha_c) or a model zip (default: sacha)")
    plan.add_argument("--map", default="den312d", help="MovingAI map name (default: den312d)")
    plan.add_argument("--scen-dir", type=Path, help="folder of the map's .scen files (default: the shipped scenarios)")
    plan.add_argument("--scen-files", type=int, default=5, help="scenario files, the first K (default: 5)")
    plan.add_argument("--deterministic", action="store_true", help="SACHA takes the argmax action (default: samples, seeded)")
    train = parser.add_argument_group("training demo (--train)")
    train.add_argument("--policy", choices=("sacha", "greedy"), default="sacha",
                       help="with --train: train SACHA and compare it with greedy (default), or roll out greedy only")
    train.add_argument("--minutes", type=float, default=5.0, help="training time budget")
    train.add_argument("--timesteps", type=int, default=None, help="train this many agent-steps instead of --minutes")
    train.add_argument("--size", type=int, default=8, help="side of the square random maps")
    train.add_argument("--density", type=float, default=0.15, help="obstacle density of the maps")
    train.add_argument("--instances", type=int, default=8, help="training instances (of --agents agents each)")
    train.add_argument("--episodes", type=int, default=20, help="unseen evaluation instances")
    train.add_argument("--curve", default="demo_curve.png", help="PNG of the training success rate over agent-steps")
    train.add_argument("--save", default=None, help="save the trained model to this zip")
    parser.add_argument("--agents", type=int, default=None, help="number of agents (default: 16; 4 with --train)")
    parser.add_argument("--max-steps", type=int, default=None,
                        help="episode step limit (default: the paper's, 256 or 512 on warehouse; 64 with --train)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the sampled actions, the maps and the instances")
    parser.add_argument("--cell-size", type=int, default=None,
                        help="pixels per cell in the picture (default: 6; 16 with --train)")
    parser.add_argument("--out", default=None,
                        help="picture of an episode: GIF of a SACHA episode (default demo_episode.gif; PNG with --train)")
    args = parser.parse_args(argv)
    _positive(parser, args, ("agents", "max_steps", "instances", "episodes", "cell_size", "scen_files", "size", "timesteps"))
    if not args.minutes > 0:
        parser.error(f"--minutes must be positive, got {args.minutes}")
    if not 0.0 <= args.density < 1.0:
        parser.error(f"--density must lie in [0, 1), got {args.density}")
    if args.save is not None:
        _check_writable(parser, "--save", Path(args.save))
    defaults = {"agents": 4, "max_steps": 64, "cell_size": 16, "out": "demo_episode.png"} if args.train else \
        {"agents": 16, "max_steps": None, "cell_size": 6, "out": "demo_episode.gif"}
    for name, value in defaults.items():
        if getattr(args, name) is None:
            setattr(args, name, value)
    _check_writable(parser, "--out", Path(args.out))
    if args.train and args.policy == "sacha":
        _check_writable(parser, "--curve", Path(args.curve))
    return args


# ------------------------------------------------------------------ the planning demo (default)
def demo_setting(args: argparse.Namespace) -> Setting:
    """The demo's setting: the first ``--scen-files`` scenarios of ``--map`` with ``--agents`` agents (checked now)."""
    map_path = resolve_data_file(args.map, ".map", MAPS_PATH_ENV)
    name = map_path.stem
    scen_paths = find_scen_files(name, args.scen_dir)[: args.scen_files]
    if not scen_paths:
        raise ValueError(f"no scenario files for map {name!r}" + (f" in {args.scen_dir}" if args.scen_dir else ""))
    setting = Setting(name, map_path, args.agents, tuple(scen_paths), args.max_steps or paper_max_steps(name))
    check_settings([setting])  # every instance valid before the first episode
    return setting


def planning_demo(args: argparse.Namespace) -> dict[str, dict[str, Any]]:
    """Run the four demo policies on the demo setting, print the table and draw one SACHA episode."""
    from sb3_sacha.render import render_episode

    setting = demo_setting(args)
    model = resolve_policy(args.model, heuristic_norm="relative")
    mode = "argmax" if args.deterministic else f"sampled, seed {args.seed}"
    print(f"{setting.map_name}, {setting.n_agents} agents, {len(setting.scen_paths)} scenario files "
          f"({setting.scen_paths[0].parent}), {setting.max_steps} steps; SACHA = {args.model} ({mode})", flush=True)
    print(f"{'policy':<16} {'success':>7} {'avg step':>9} {'collisions':>11} {'s/instance':>11}   (collisions per agent-step)")
    table: dict[str, dict[str, Any]] = {}
    for label, (spec, shield) in DEMO_POLICIES.items():
        source = resolve_policy(spec, shield) if spec else type(model)(model.spec, model.kind, shield, model.model)
        row = run_setting(setting, source, seed=args.seed, deterministic=args.deterministic or spec is not None)
        table[label] = row
        print(f"{label:<16} {row['success_rate']:>7.2f} {row['avg_step']:>9.1f} {row['collisions_per_agent_step']:>11.4f} "
              f"{row['runtime_s']:>11.2f}", flush=True)
    scenario = read_scen(setting.scen_paths[0])
    n = setting.n_agents
    env = POMAPFEnv(load_map(setting.map_path), scenario.starts[:n], scenario.goals[:n], max_episode_steps=setting.max_steps)
    drawn: dict[str, Any] = {}

    def draw(target: Path) -> None:
        drawn.update(render_episode(model, env, target, cell_size=args.cell_size, seed=args.seed,
                                    deterministic=args.deterministic))

    written = _save_or_keep_picture(args.out, draw, "picture")
    result = "solved" if drawn["metrics"]["success"] else "not solved"
    print(f"\nwrote {written}: SACHA on {setting.scen_paths[0].name} ({result} in {drawn['paths'].shape[1] - 1} steps)")
    return table


# ------------------------------------------------------------------ the training demo (--train)
def make_venv(args: argparse.Namespace, instances: int, seed: int) -> AgentVecEnv:
    kwargs = {"num_agents": args.agents, "map_size": args.size, "density": args.density, "max_episode_steps": args.max_steps}
    venv = AgentVecEnv([lambda: make_pomapf("POMAPF-v0", **kwargs) for _ in range(instances)])
    venv.seed(seed)
    return venv


def evaluate(policy_for: Callable[[AgentVecEnv], Policy], venv: AgentVecEnv, deterministic: bool = True) -> list[dict]:
    """Metrics of the first episode of every instance of ``venv``, played by ``policy_for(venv)``."""
    policy, obs = policy_for(venv), venv.reset()
    state, starts = None, np.ones(venv.num_envs, dtype=bool)
    results: dict[int, dict[str, Any]] = {}
    while len(results) < venv.num_instances:
        actions, state = policy.predict(obs, state, starts, deterministic=deterministic)
        obs, _, starts, infos = venv.step(actions)
        for row, metrics in finished_episodes(infos):
            results.setdefault(int(venv.agent_instance[row]), metrics)
    return [results[b] for b in range(venv.num_instances)]


def picture_episode(policy_for: Callable[[AgentVecEnv], Policy], venv: AgentVecEnv) -> tuple[Any, np.ndarray, list]:
    """One episode of a one-instance ``venv``: its instance, the agents' final cells and their trails."""
    policy, obs = policy_for(venv), venv.reset()
    instance = venv.get_attr("instance")[0]
    state, starts, path = None, np.ones(venv.num_envs, dtype=bool), [venv.positions]
    while True:
        actions, state = policy.predict(obs, state, starts, deterministic=True)
        obs, _, starts, infos = venv.step(actions)
        if starts.any():
            path.append(np.stack([info["terminal_observation"]["position"] for info in infos]))
            return instance, path[-1], list(np.stack(path, axis=1))
        path.append(venv.positions)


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


def save_or_keep(model: Any, path: str) -> Path:
    """Save ``model`` to ``path``; if that fails, to a temporary file, and say where (the training is never lost)."""
    try:
        model.save(path)
        print(f"saved the model to {path}")
        return Path(path)
    except OSError as error:
        import tempfile

        fallback = Path(tempfile.mkdtemp(prefix="sb3_sacha_demo_")) / "model.zip"
        model.save(fallback)
        print(f"could not write {path} ({error.strerror or error}); the model is saved in {fallback}")
        return fallback


def _summary(label: str, results: list[dict]) -> str:
    success = np.mean([m["success"] for m in results])
    avg_step = np.mean([m["avg_step"] for m in results])
    collisions = np.mean([m["collisions"] / max(m["num_agents"] * m["steps"], 1) for m in results])
    return f"{label:<22} {success:>7.2f} {avg_step:>9.1f} {collisions:>11.4f}"


def save_learning_curve(path: str, points: list[tuple[int, float]]) -> bool:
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
    instance, final, trails = picture_episode(policies[label][0], make_venv(args, 1, eval_seed))
    print(f"\nfinal state of an episode of the {label} (A.. agents, a.. their goals, * agent on its goal, @ obstacle):")
    print(render_ansi(instance.grid, final, instance.goals))
    image = render_rgb(instance.grid, final, instance.goals, cell_size=args.cell_size, trails=trails)
    written = _save_or_keep_picture(args.out, lambda target: save_image(target, image), "picture")
    print(f"\nwrote {written} ({image.shape[1]}x{image.shape[0]} pixels)")
    if curve:
        written = _save_or_keep_picture(args.curve, lambda target: save_learning_curve(str(target), curve), "curve")
        print(f"wrote {written} (training success rate over agent-steps)")
    return table[label]


def check_training_demo(args: argparse.Namespace) -> None:
    """What the training demo needs, checked before it trains: its environments (one is built and reset) and
    matplotlib for the learning curve."""
    make_venv(args, 1, args.seed).reset()
    if args.policy == "sacha":
        from sb3_sacha.evaluation.report import require_matplotlib

        require_matplotlib()


def _fail(error: BaseException) -> SystemExit:
    message = str(error).splitlines()[0] if str(error) else type(error).__name__
    print(f"sb3-sacha demo: error: {message}", file=sys.stderr)
    return SystemExit(EXIT_BAD_INPUT)


def main(argv: Sequence[str] | None = None) -> Any:
    """Run the demo: the planning table (a dict label -> result row), or with ``--train`` the training demo's metrics.

    Bad input ends it before any episode or training with one line on stderr and exit status 2."""
    args = parse_args(argv)
    if args.train:
        try:
            check_training_demo(args)
        except (ValueError, OSError, ImportError) as error:
            raise _fail(error) from None
        return training_demo(args)
    try:
        return planning_demo(args)
    except (ValueError, OSError, ImportError) as error:
        raise _fail(error) from None


if __name__ == "__main__":
    main()
