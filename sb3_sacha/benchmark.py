"""``sb3-sacha benchmark``: the paper's evaluation protocol (Section VI-C) on MovingAI maps, beside its Table II.

For every map and number of agents n, the instances are the first n agents of each of the first K scenario files
of the map. Success rate and average step per agent are judged from the recorded paths (the ones
``--save-paths`` writes), independently of the environment. See docs/evaluation.md.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sb3_sacha.envs.config import DEFAULT_VERTEX_CONFLICTS, HEURISTIC_NORMS, VERTEX_CONFLICT_RULES
from sb3_sacha.envs.maps import MAPS_PATH_ENV, SCEN_PATH_ENV, find_scen_files, read_scen, search_dirs
from sb3_sacha.evaluation.atomic import atomic_dir, atomic_file
from sb3_sacha.evaluation.paper import PAPER_AGENTS, PAPER_MAPS, paper_max_steps
from sb3_sacha.evaluation.policies import SHIELDS, PolicySource, execution_mode_default, resolve_policy
from sb3_sacha.evaluation.report import format_table, plot_results, require_matplotlib
from sb3_sacha.evaluation.runner import EnvSettings, Setting, run_settings
from sb3_sacha.evaluation.solutions import solution_filename, write_json_atomic

__all__ = ["build_parser", "main", "plan_settings"]

EXIT_BAD_INPUT = 2


class BadInput(ValueError):
    """A user error reported as one line on stderr with exit status 2."""


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _int_list(text: str) -> list[int]:
    return [_positive_int(part) for part in text.split(",") if part.strip()]


def _name_list(text: str) -> list[str]:
    names = [part.strip() for part in text.split(",") if part.strip()]
    return [name[: -len(".map")] if name.endswith(".map") else name for name in names]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sb3-sacha benchmark", description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", help="a SACHA / SACHA(C) model zip, or a baseline name (greedy, pibt)")
    parser.add_argument("--maps-dir", type=Path,
                        help=f"folder of the .map files (default: ${MAPS_PATH_ENV}, then cwd, then the shipped maps)")
    parser.add_argument("--scen-dir", type=Path, help=f"folder of the .scen files (default: ${SCEN_PATH_ENV}, then cwd, "
                        "then the shipped dev scenarios when those hold none of the map)")
    parser.add_argument("--maps", type=_name_list, default=list(PAPER_MAPS),
                        help=f"comma-separated map names (default: {','.join(PAPER_MAPS)})")
    parser.add_argument("--agents", type=_int_list, default=list(PAPER_AGENTS),
                        help="comma-separated numbers of agents (default: 4,8,16,32,64)")
    parser.add_argument("--scen-files", type=_positive_int, default=25, metavar="K",
                        help="use the first K scenario files {map}-*.scen of each map, by trailing number (default: 25)")
    parser.add_argument("--scen-label", metavar="LABEL",
                        help="only scenario files {map}-LABEL-{k}.scen (e.g. dev, random, even); default: all")
    parser.add_argument("--max-steps", type=_positive_int, help="step limit (default: the paper's, 256; 512 on warehouse)")
    parser.add_argument("--shield", choices=SHIELDS, help="make the policy's actions collision-free with PIBT")
    parser.add_argument("--save-paths", type=Path, metavar="DIR", help="write one solution JSON per episode into DIR")
    parser.add_argument("--out", type=Path, metavar="FILE.json", help="write the results and the configuration")
    parser.add_argument("--markdown", type=Path, metavar="FILE.md", help="write the results table as markdown")
    parser.add_argument("--figure", type=Path, metavar="FILE.png", help="success-rate figure like the paper's Fig. 2")
    parser.add_argument("--workers", type=_positive_int, default=1, help="processes, settings split among them (default: 1)")
    parser.add_argument("--seed", type=int, default=0, help="seed of stochastic policies and tie breaks (default: 0)")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--deterministic", dest="deterministic", action="store_true", default=None,
                      help="a model takes its most probable actions (the argmax)")
    mode.add_argument("--stochastic", dest="deterministic", action="store_false",
                      help="a model samples its actions, seeded by --seed (the default for models; docs/evaluation.md)")
    parser.add_argument("--fov-size", type=_positive_int, default=9, help="field of view L, must match the model (default: 9)")
    parser.add_argument("--num-neighbors", type=_positive_int, default=3,
                        help="observation slots K, must match the model (default: 3)")
    parser.add_argument("--heuristic-norm", choices=HEURISTIC_NORMS, default="relative",
                        help="heuristic channel normalisation of the model's training (default: relative)")
    parser.add_argument("--vertex-conflicts", choices=VERTEX_CONFLICT_RULES, default=DEFAULT_VERTEX_CONFLICTS,
                        help="who enters a cell several agents move into (docs/environment.md; default: %(default)s)")
    parser.add_argument("--from-json", type=Path, nargs="+", metavar="FILE",
                        help="run nothing: report the results of earlier --out files (table, --markdown, --figure)")
    parser.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    return parser


# ------------------------------------------------------------------ planning (all input checked before running)
def _find_map(name: str, maps_dir: Path | None) -> Path:
    dirs = [maps_dir] if maps_dir is not None else search_dirs(MAPS_PATH_ENV)
    for directory in dirs:
        candidate = directory / f"{name}.map"
        if candidate.is_file():
            return candidate
    if maps_dir is not None:
        raise BadInput(f"map file {maps_dir / (name + '.map')} not found")
    raise BadInput(f"map {name!r} not found: no {name}.map in {', '.join(str(d) for d in dirs)} (set --maps-dir or "
                   f"${MAPS_PATH_ENV})")


def _find_scens(name: str, scen_dir: Path | None, count: int, n_agents: int, label: str | None) -> tuple[Path, ...]:
    if scen_dir is not None and not scen_dir.is_dir():
        raise BadInput(f"scenario folder {scen_dir} not found")
    found = find_scen_files(name, scen_dir, label)
    pattern = f"{name}-*.scen" if label is None else f"{name}-{label}-*.scen"
    where = str(scen_dir) if scen_dir is not None else f"${SCEN_PATH_ENV}, the cwd and the shipped scenarios"
    if len(found) < count:
        raise BadInput(f"map {name!r}: {len(found)} scenario file(s) {pattern} in {where}, --scen-files asks for {count}")
    chosen = tuple(found[:count])
    for path in chosen:
        try:
            held = read_scen(path).n_agents
        except ValueError as error:
            raise BadInput(str(error).splitlines()[0]) from None
        if held < n_agents:
            raise BadInput(f"{path}: holds {held} agents, --agents asks for {n_agents}")
    return chosen


def plan_settings(args: argparse.Namespace) -> list[Setting]:
    """Every (map, agents) setting of the run, with its files; BadInput naming the first missing or short file."""
    if not args.maps or not args.agents:
        raise BadInput("--maps and --agents need at least one value each")
    settings = []
    for name in args.maps:
        map_path = _find_map(name, args.maps_dir)
        scens = _find_scens(name, args.scen_dir, args.scen_files, max(args.agents), args.scen_label)
        max_steps = args.max_steps or paper_max_steps(name)
        for n in args.agents:
            settings.append(Setting(name, map_path, n, scens, max_steps, index=len(settings)))
    return settings


def _check_output(path: Path | None, option: str) -> None:
    if path is not None and path.is_dir():
        raise BadInput(f"{option} {path} is a folder, expected a file name")


# ------------------------------------------------------------------ outputs (written only once everything ran)
def _write_solutions(target: Path, solutions: list[dict[str, Any]]) -> None:
    """Write every solution into a staging folder next to ``target``, then move them into place."""
    with atomic_dir(target) as staging:
        for solution in solutions:
            name = solution_filename(solution["scen"], solution["n_agents"])
            (staging / name).write_text(json.dumps(solution, separators=(",", ":")) + "\n")


def _write_text_atomic(path: Path, text: str) -> None:
    with atomic_file(path) as temporary:
        temporary.write_text(text)


def _write_figure(path: Path, results: dict[str, list[dict[str, Any]]]) -> None:
    with atomic_file(path if path.suffix else path.with_suffix(".png")) as temporary:
        plot_results(results, temporary)


def _report(args: argparse.Namespace, results: dict[str, list[dict[str, Any]]]) -> None:
    print(format_table(results), end="")
    if args.markdown is not None:
        _write_text_atomic(args.markdown, format_table(results, markdown=True))
    if args.figure is not None:
        _write_figure(args.figure, results)


def _load_results(paths: Sequence[Path]) -> dict[str, list[dict[str, Any]]]:
    results: dict[str, list[dict[str, Any]]] = {}
    for path in paths:
        try:
            data = json.loads(path.read_text())
            rows, label = data["results"], data.get("config", {}).get("label", path.stem)
        except FileNotFoundError:
            raise BadInput(f"results file {path} not found") from None
        except (json.JSONDecodeError, KeyError, TypeError, AttributeError) as error:
            raise BadInput(f"{path}: not a benchmark results file ({type(error).__name__}: {error})") from None
        results[label if label not in results else f"{label} ({path.stem})"] = rows
    return results


def _progress(quiet: bool):
    def show(row: dict[str, Any]) -> None:
        if not quiet:
            print(f"{row['map']:>24} {row['n_agents']:>3} agents: success {100 * row['success_rate']:5.1f}%, "
                  f"avg step {row['avg_step']:7.2f}, {row['runtime_s']:.3f} s/instance", file=sys.stderr, flush=True)
    return show


def _run(args: argparse.Namespace) -> int:
    if args.from_json:
        if args.out or args.save_paths:
            raise BadInput("--from-json only reports: --out and --save-paths need a run")
        if args.figure is not None:
            require_matplotlib()
        _report(args, _load_results(args.from_json))
        return 0
    if not args.policy:
        raise BadInput("--policy is required (a model zip or a baseline name)")
    for path, option in ((args.out, "--out"), (args.markdown, "--markdown"), (args.figure, "--figure")):
        _check_output(path, option)
    if args.save_paths is not None and args.save_paths.exists() and not args.save_paths.is_dir():
        raise BadInput(f"--save-paths {args.save_paths} exists and is not a folder")
    if args.figure is not None:
        require_matplotlib()
    settings = plan_settings(args)
    env_settings = EnvSettings(args.fov_size, args.num_neighbors, args.heuristic_norm, args.vertex_conflicts)
    source: PolicySource = resolve_policy(args.policy, args.shield, args.fov_size, args.num_neighbors)
    if args.deterministic is None:  # models sample by default, baselines break their ties by the seeded rule
        args.deterministic = execution_mode_default(source)
    began = time.perf_counter()
    rows = run_settings(settings, source, env_settings, args.seed, args.deterministic, args.save_paths is not None,
                        args.workers, _progress(args.quiet))
    solutions = [solution for row in rows for solution in row.pop("solutions", [])]
    config = {
        "policy": args.policy, "label": source.label, "kind": source.kind, "shield": args.shield,
        "maps": list(args.maps), "agents": list(args.agents), "scen_files": args.scen_files, "scen_label": args.scen_label,
        "max_steps": {name: args.max_steps or paper_max_steps(name) for name in args.maps},
        "seed": args.seed, "deterministic": args.deterministic, "workers": args.workers,
        "maps_dir": str(args.maps_dir) if args.maps_dir else None, "scen_dir": str(args.scen_dir) if args.scen_dir else None,
        "data_dirs": {"maps": sorted({str(s.map_path.resolve().parent) for s in settings}),
                      "scen": sorted({str(p.resolve().parent) for s in settings for p in s.scen_paths})},
        "fov_size": args.fov_size, "num_neighbors": args.num_neighbors, "heuristic_norm": args.heuristic_norm,
        "vertex_conflicts": args.vertex_conflicts, "wall_s": time.perf_counter() - began, "version": _version(),
    }
    if args.save_paths is not None:
        _write_solutions(args.save_paths, solutions)
    if args.out is not None:
        write_json_atomic(args.out, {"results": rows, "config": config}, indent=1)
    _report(args, {source.label: rows})
    bad = sum(row["violations"] + row["judge_mismatches"] for row in rows)
    if bad:
        print(f"warning: {bad} invalid or misjudged episode record(s); see 'violations' and 'judge_mismatches'",
              file=sys.stderr)
    return 0


def _version() -> str:
    from sb3_sacha import __version__

    return __version__


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark; 0 on success, 2 (with one line on stderr) on bad input."""
    args = build_parser().parse_args(argv)
    try:
        return _run(args)
    except (BadInput, ValueError, FileNotFoundError, ImportError) as error:
        message = str(error).splitlines()[0] if str(error) else type(error).__name__
        print(f"sb3-sacha benchmark: error: {message}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
