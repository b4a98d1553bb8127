"""``sb3-sacha render``: draw one episode of a policy as a GIF (every step), PNG or SVG (the final state).

Drawn like the paper's Fig. 1 with :mod:`sb3_sacha.envs.rendering`: the grid, the agents and their goals in
matching colours, their trails, and optionally one agent's field of view. From Python: :func:`render_episode`.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sb3_sacha.cli import OneLineParser
from sb3_sacha.cli_types import agent_index, positive_float, positive_int
from sb3_sacha.common.atomic import OutputError, atomic_file, check_writable, keep_in_temp
from sb3_sacha.common.validation import check_positive_int
from sb3_sacha.envs.config import DEFAULT_VERTEX_CONFLICTS, HEURISTIC_NORMS, VERTEX_CONFLICT_RULES
from sb3_sacha.envs.maps import load_map, read_scen
from sb3_sacha.envs.pomapf import POMAPFEnv
from sb3_sacha.envs.rendering import BACKGROUND, FOV_BACKGROUND, OBSTACLE, agent_colors, goal_colors, render_rgb
from sb3_sacha.evaluation.paper import paper_max_steps
from sb3_sacha.evaluation.policies import (
    SHIELDS,
    PolicySource,
    execution_mode_default,
    pomapf_row_observation,
    resolve_policy,
)

__all__ = ["FORMATS", "episode_frames", "main", "render_episode", "run_episode", "svg_image"]

FORMATS = (".gif", ".png", ".svg")
EXIT_BAD_INPUT = 2
EXIT_OUTPUT_KEPT = 1  # the picture could not be written where asked and was kept in a temporary file
_BAR = OBSTACLE  # colour of the time bar along the bottom edge of GIF frames


def _bind(policy: Any, env: POMAPFEnv, shield: str | None, seed: int | None) -> Any:
    """A predictor bound to ``env``: from a name / model path / PolicySource, or a model object as is."""
    if isinstance(policy, (str, os.PathLike)):
        policy = resolve_policy(os.fspath(policy), shield, env.fov_size, env.num_neighbors)
    if isinstance(policy, PolicySource):
        if shield is not None and policy.shield != shield:
            policy = PolicySource(policy.spec, policy.kind, shield, policy.model)
        return policy.bind(env, seed)[0]
    if not hasattr(policy, "predict"):
        raise TypeError(f"policy must be a name, a model path or an object with predict(), got {type(policy).__name__}")
    if shield is not None:
        from sb3_sacha.baselines.shield import ShieldedPolicy

        return ShieldedPolicy(policy, env, seed=seed)
    return policy


def run_episode(policy: Any, env: POMAPFEnv, seed: int | None = None, deterministic: bool = True,
                shield: str | None = None) -> tuple[np.ndarray, dict[str, Any]]:
    """One episode of ``policy`` on ``env``: the paths (n, T + 1, 2) and the environment's episode metrics."""
    if not isinstance(env, POMAPFEnv):
        raise TypeError(f"env must be a POMAPFEnv, got {type(env).__name__}")
    if seed is not None:
        import torch

        torch.manual_seed(seed)
    predictor = _bind(policy, env, shield, seed)
    obs, info = env.reset(seed=seed)
    cells, state = [info["positions"]], None
    while True:
        actions, state = predictor.predict(pomapf_row_observation(obs, env.positions), state, None, deterministic)
        obs, _, terminated, truncated, info = env.step(np.asarray(actions).reshape(-1))
        cells.append(info["positions"])
        if terminated or truncated:
            return np.stack(cells, axis=1), info["episode_metrics"]


def _mark_time(frame: np.ndarray, t: int, steps: int) -> None:
    """A time bar along the bottom pixel row; it also keeps consecutive frames distinct (pillow merges equal ones)."""
    width = frame.shape[1]
    frame[-1, : int(np.ceil(width * t / max(steps, 1)))] = _BAR
    if width <= steps:  # the bar may not grow every frame: alternate the last pixel
        frame[-1, -1] = _BAR if t % 2 else BACKGROUND


def episode_frames(grid: np.ndarray, goals: np.ndarray, paths: np.ndarray, cell_size: int = 12, trails: bool = True,
                   fov: tuple[int, int] | None = None, time_bar: bool = True) -> list[np.ndarray]:
    """RGB frames of every time step 0..T (T + 1 frames) of the episode ``paths`` (n, T + 1, 2)."""
    steps = paths.shape[1] - 1
    frames = []
    for t in range(steps + 1):
        frame = render_rgb(grid, paths[:, t], goals, cell_size=cell_size,
                           trails=list(paths[:, : t + 1]) if trails else None, fov=fov)
        if time_bar:
            _mark_time(frame, t, steps)
        frames.append(frame)
    return frames


def _hex(color: np.ndarray) -> str:
    return "#" + "".join(f"{int(v):02x}" for v in color)


def svg_image(grid: np.ndarray, goals: np.ndarray, paths: np.ndarray, cell_size: int = 12, trails: bool = True,
              fov: tuple[int, int] | None = None) -> str:
    """The final state of the episode as SVG text, ``cols * cell_size`` x ``rows * cell_size`` pixels."""
    grid = np.asarray(grid, dtype=bool)
    rows, cols = grid.shape
    n, s = len(goals), cell_size
    colors, fills = agent_colors(n), goal_colors(agent_colors(n))
    final = paths[:, -1]
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{cols * s}" height="{rows * s}" '
             f'viewBox="0 0 {cols * s} {rows * s}">',
             f'<rect width="{cols * s}" height="{rows * s}" fill="{_hex(BACKGROUND)}"/>']
    if fov is not None:
        agent, size = fov
        r0, c0 = final[agent] - size // 2
        top, left = max(r0, 0), max(c0, 0)
        bottom, right = min(r0 + size, rows), min(c0 + size, cols)
        parts.append(f'<rect x="{left * s}" y="{top * s}" width="{(right - left) * s}" height="{(bottom - top) * s}" '
                     f'fill="{_hex(FOV_BACKGROUND)}" stroke="{_hex(colors[agent])}"/>')
    for r in range(rows):  # obstacles as horizontal runs
        padded = np.concatenate([[False], grid[r], [False]])
        edges = np.flatnonzero(padded[1:] != padded[:-1])
        for start, stop in zip(edges[::2], edges[1::2]):
            parts.append(f'<rect x="{start * s}" y="{r * s}" width="{(stop - start) * s}" height="{s}" '
                         f'fill="{_hex(OBSTACLE)}"/>')
    inset = max(1, round(s * 0.12))
    for i in range(n - 1, -1, -1):
        r, c = goals[i]
        parts.append(f'<rect x="{c * s + inset}" y="{r * s + inset}" width="{s - 2 * inset}" height="{s - 2 * inset}" '
                     f'fill="{_hex(fills[i])}" stroke="{_hex(colors[i])}"/>')
    if trails:
        for i in range(n):
            points = " ".join(f"{c * s + s / 2:g},{r * s + s / 2:g}" for r, c in paths[i])
            parts.append(f'<polyline points="{points}" fill="none" stroke="{_hex(colors[i])}" '
                         f'stroke-width="{max(1, s // 8)}"/>')
    for i in range(n - 1, -1, -1):
        r, c = final[i]
        parts.append(f'<circle cx="{c * s + s / 2:g}" cy="{r * s + s / 2:g}" r="{0.4 * s:g}" fill="{_hex(colors[i])}" '
                     f'stroke="#1e1e1e"/>')
    parts.append("</svg>")
    return "\n".join(parts) + "\n"


def _save(out: Path, grid: np.ndarray, goals: np.ndarray, paths: np.ndarray, cell_size: int, trails: bool,
          fov: tuple[int, int] | None, fps: float) -> None:
    """Write the picture through a temporary file in the same folder, renamed into place at the end."""
    suffix = out.suffix.lower()
    with atomic_file(out) as temporary:
        if suffix == ".svg":
            temporary.write_text(svg_image(grid, goals, paths, cell_size, trails, fov))
            return
        try:
            from PIL import Image
        except ImportError as error:
            raise ImportError("rendering PNG or GIF needs pillow: pip install 'sb3-sacha[render]'") from error
        if suffix == ".png":
            frame = render_rgb(grid, paths[:, -1], goals, cell_size=cell_size, trails=list(paths) if trails else None,
                               fov=fov)
            Image.fromarray(frame).save(temporary, format="PNG")
        else:
            images = [Image.fromarray(frame) for frame in episode_frames(grid, goals, paths, cell_size, trails, fov)]
            images[0].save(temporary, format="GIF", save_all=True, append_images=images[1:],
                           duration=max(1, round(1000 / fps)), loop=0)


def render_episode(policy_or_name: Any, env: POMAPFEnv, out: str | os.PathLike, *, cell_size: int = 12,
                   fov_agent: int | None = None, trails: bool = True, shield: str | None = None, seed: int | None = None,
                   deterministic: bool = True, fps: float = 4.0) -> dict[str, Any]:
    """Run one episode of a policy (a baseline name, a model zip path, a PolicySource or a model) on ``env`` and
    draw it to ``out``: ``.gif`` one frame per time step (T + 1), ``.png`` / ``.svg`` the final state with the
    trails. Returns ``{"paths": (n, T + 1, 2), "metrics": the environment's episode metrics, "out": Path}``."""
    out = Path(out)
    if out.suffix.lower() not in FORMATS:
        raise ValueError(f"{out}: unknown picture format {out.suffix!r}; use one of {', '.join(FORMATS)}")
    check_positive_int("cell_size", cell_size)
    if isinstance(fps, bool) or not isinstance(fps, (int, float, np.number)) or not math.isfinite(fps) or fps <= 0:
        raise ValueError(f"fps must be a positive finite number, got {fps!r}")
    if fov_agent is not None and not 0 <= fov_agent < env.num_agents:
        raise ValueError(f"--fov agent {fov_agent} out of range for {env.num_agents} agents")
    paths, metrics = run_episode(policy_or_name, env, seed, deterministic, shield)
    inst = env.instance
    fov = None if fov_agent is None else (int(fov_agent), env.fov_size)
    _save(out, inst.grid, inst.goals, paths, int(cell_size), trails, fov, fps)
    return {"paths": paths, "metrics": metrics, "out": out}


# ------------------------------------------------------------------ command line
def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="sb3-sacha render", description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", required=True, help="a SACHA / SACHA(C) model zip, or a baseline name")
    parser.add_argument("--map", required=True, help="a .map file, or a map name looked up in $SB3_SACHA_MAPS")
    parser.add_argument("--scen", help="a .scen file or name (default: a random instance on the map)")
    parser.add_argument("--agents", type=positive_int, help="number of agents (the first n of --scen; default all of it)")
    parser.add_argument("--out", type=Path, required=True, help="episode.gif, .png or .svg")
    parser.add_argument("--max-steps", type=positive_int, help="step limit (default: the paper's, 256; 512 on warehouse)")
    parser.add_argument("--fov", type=agent_index, metavar="AGENT", help="highlight this agent's field of view")
    parser.add_argument("--cell-size", type=positive_int, default=12, help="pixels per cell (default: 12)")
    parser.add_argument("--fps", type=positive_float, default=4.0, help="GIF frames per second (default: 4)")
    parser.add_argument("--no-trails", dest="trails", action="store_false", help="do not draw the agents' trails")
    parser.add_argument("--shield", choices=SHIELDS, help="make the policy's actions collision-free with PIBT")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random instance and stochastic policies (default: 0)")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--deterministic", dest="deterministic", action="store_true", default=None,
                      help="a model takes its most probable actions (the argmax)")
    mode.add_argument("--stochastic", dest="deterministic", action="store_false",
                      help="a model samples its actions, seeded by --seed (the default for models)")
    parser.add_argument("--fov-size", type=positive_int, default=9, help="field of view L, must match the model (default: 9)")
    parser.add_argument("--num-neighbors", type=positive_int, default=3,
                        help="observation slots K, must match the model (default: 3)")
    parser.add_argument("--heuristic-norm", choices=HEURISTIC_NORMS, default="relative",
                        help="heuristic channel normalisation of the model's training (default: relative)")
    parser.add_argument("--vertex-conflicts", choices=VERTEX_CONFLICT_RULES, default=DEFAULT_VERTEX_CONFLICTS,
                        help="who enters a cell several agents move into (docs/environment.md; default: %(default)s)")
    return parser


def _make_env(args: argparse.Namespace) -> POMAPFEnv:
    grid = load_map(args.map)
    name = Path(args.map).stem
    max_steps = args.max_steps if args.max_steps is not None else paper_max_steps(name)
    settings = {"max_episode_steps": max_steps, "fov_size": args.fov_size, "num_neighbors": args.num_neighbors,
                "heuristic_norm": args.heuristic_norm, "vertex_conflicts": args.vertex_conflicts}
    if args.scen is None:
        if args.agents is None:
            raise ValueError("--agents is required without --scen")
        return POMAPFEnv(grid, num_agents=args.agents, seed=args.seed, **settings)
    scenario = read_scen(args.scen)
    n = scenario.n_agents if args.agents is None else args.agents
    if n > scenario.n_agents:
        raise ValueError(f"{args.scen}: holds {scenario.n_agents} agents, --agents asks for {n}")
    if (scenario.height, scenario.width) != grid.shape:
        raise ValueError(f"{args.scen}: scenario for a {scenario.width}x{scenario.height} map, {args.map} is "
                         f"{grid.shape[1]}x{grid.shape[0]}")
    return POMAPFEnv(grid, scenario.starts[:n], scenario.goals[:n], **settings)


def _save_or_keep(out: Path, result: dict[str, Any], env: POMAPFEnv, args: argparse.Namespace) -> Path | None:
    """Write the picture of a finished episode to ``out``; if that fails, to a temporary file, whose path is printed."""
    inst = env.instance
    fov = None if args.fov is None else (int(args.fov), env.fov_size)
    picture = (inst.grid, inst.goals, result["paths"], args.cell_size, args.trails, fov, args.fps)
    try:
        _save(out, *picture)
        return None
    except OSError as error:
        kept = keep_in_temp(lambda target: _save(target, *picture), out, prefix="sb3-sacha-render-")
        reason = error.reason if isinstance(error, OutputError) else error.strerror or str(error)
        print(f"sb3-sacha render: error: cannot write {out}: {reason}; the picture is kept in {kept}", file=sys.stderr)
        return kept


def _prepare(args: argparse.Namespace) -> tuple[POMAPFEnv, PolicySource]:
    """Everything checked before the episode runs: the picture's name and folder, the map, the instance, the policy
    (a model against the environment's settings)."""
    if args.out.suffix.lower() not in FORMATS:
        raise ValueError(f"{args.out}: unknown picture format {args.out.suffix!r}; use one of {', '.join(FORMATS)}")
    check_writable(args.out, "--out")
    if args.out.suffix.lower() != ".svg":
        try:
            import PIL  # noqa: F401
        except ImportError:
            raise ImportError("rendering PNG or GIF needs pillow: pip install 'sb3-sacha[render]'") from None
    env = _make_env(args)
    if args.fov is not None and args.fov >= env.num_agents:
        raise ValueError(f"--fov agent {args.fov} out of range for {env.num_agents} agents")
    source = resolve_policy(args.policy, args.shield, args.fov_size, args.num_neighbors, heuristic_norm=args.heuristic_norm)
    return env, source


def main(argv: Sequence[str] | None = None) -> int:
    """Render one episode; 0 on success, 2 (with one line on stderr) on bad input, 1 when the picture had to be kept
    in a temporary file."""
    args = build_parser().parse_args(argv)
    try:
        env, source = _prepare(args)
        if args.deterministic is None:
            args.deterministic = execution_mode_default(source)
        paths, metrics = run_episode(source, env, args.seed, args.deterministic, args.shield)
    except (ValueError, OSError, ImportError) as error:
        message = str(error).splitlines()[0] if str(error) else type(error).__name__
        print(f"sb3-sacha render: error: {message}", file=sys.stderr)
        return EXIT_BAD_INPUT
    kept = _save_or_keep(args.out, {"paths": paths}, env, args)
    where = kept if kept is not None else args.out
    print(f"wrote {where}: {env.num_agents} agents, {metrics['steps']} steps, "
          f"{'success' if metrics['success'] else 'failure'}, average step {metrics['avg_step']:.2f}")
    return 0 if kept is None else EXIT_OUTPUT_KEPT


if __name__ == "__main__":
    sys.exit(main())
