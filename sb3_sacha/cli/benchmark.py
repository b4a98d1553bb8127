"""``sb3-sacha benchmark``: the paper's evaluation protocol (Section VI-C) on MovingAI maps, beside its Table II.

For every map and number of agents n, the instances are the first n agents of each of the first K scenario files
of the map. Success rate and average step per agent are judged from the recorded paths (the ones
``--save-paths`` writes), independently of the environment. See docs/evaluation.md.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from sb3_sacha.cli.options import (
    EXIT_INTERRUPTED,
    EXIT_OUTPUT_KEPT,
    BadInput,
    OneLineParser,
    add_env_options,
    add_policy_options,
    int_list,
    map_name_list,
    positive_int,
    run_command,
    write_or_keep,
)
from sb3_sacha.common.atomic import OutputError, atomic_file, check_writable
from sb3_sacha.envs.maps import MAPS_PATH_ENV, SCEN_PATH_ENV, find_scen_files, read_scen, search_dirs
from sb3_sacha.evaluation.paper import PAPER_AGENTS, PAPER_MAPS, paper_max_steps
from sb3_sacha.evaluation.policies import PolicySource, execution_mode_default, resolve_policy
from sb3_sacha.evaluation.report import format_table, plot_results, require_matplotlib
from sb3_sacha.evaluation.runner import EnvSettings, Setting, check_settings, run_settings
from sb3_sacha.evaluation.solutions import solution_filename

__all__ = ["build_parser", "main", "plan_settings", "progress_path"]

PROG = "sb3-sacha benchmark"


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog=PROG, description=__doc__.splitlines()[0],
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", help="a SACHA / SACHA(C) model zip, or a baseline name (greedy, pibt, pibt_swap)")
    parser.add_argument("--maps-dir", type=Path,
                        help=f"folder of the .map files (default: ${MAPS_PATH_ENV}, then cwd, then the shipped maps)")
    parser.add_argument("--scen-dir", type=Path, help=f"folder of the .scen files (default: ${SCEN_PATH_ENV}, then cwd, "
                        "then the shipped dev scenarios when those hold none of the map)")
    parser.add_argument("--maps", type=map_name_list, default=list(PAPER_MAPS),
                        help=f"comma-separated map names (default: {','.join(PAPER_MAPS)})")
    parser.add_argument("--agents", type=int_list, default=list(PAPER_AGENTS),
                        help="comma-separated numbers of agents (default: 4,8,16,32,64)")
    parser.add_argument("--scen-files", type=positive_int, default=25, metavar="K",
                        help="use the first K scenario files {map}-*.scen of each map, by trailing number (default: 25)")
    parser.add_argument("--scen-label", metavar="LABEL",
                        help="only scenario files {map}-LABEL-{k}.scen (e.g. dev, random, even); default: all")
    parser.add_argument("--save-paths", type=Path, metavar="DIR", help="write one solution JSON per episode into DIR")
    parser.add_argument("--out", type=Path, metavar="FILE.json", help="write the results and the configuration")
    parser.add_argument("--markdown", type=Path, metavar="FILE.md", help="write the results table as markdown")
    parser.add_argument("--figure", type=Path, metavar="FILE.png", help="success-rate figure like the paper's Fig. 2")
    parser.add_argument("--workers", type=positive_int, default=1, help="processes, settings split among them (default: 1)")
    add_policy_options(parser, "non-negative seed of stochastic policies and tie breaks; each setting derives its own "
                       "from it and from its map and agents (default: 0)")
    add_env_options(parser)
    parser.add_argument("--from-json", type=Path, nargs="+", metavar="FILE",
                        help="run nothing: report the results of earlier --out files (table, --markdown, --figure)")
    parser.add_argument("--resume", action="store_true",
                        help="skip the settings an interrupted or failed run with the same --out finished (kept in "
                        "FILE.progress.jsonl next to --out)")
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


def plan_settings(args: argparse.Namespace, check_files: bool = True) -> list[Setting]:
    """Every distinct (map, agents) setting of the run, with its files, in the order of the protocol.

    Maps and scenario files are found, and with ``check_files`` every map parsed and every instance validated
    (:func:`~sb3_sacha.evaluation.runner.check_settings`), so that a bad file of the last map stops the run before
    the first episode; BadInput names the first bad file.
    """
    if not args.maps or not args.agents:
        raise BadInput("--maps and --agents need at least one value each")
    settings: list[Setting] = []
    seen_maps: dict[Path, str] = {}
    for name in dict.fromkeys(args.maps):
        map_path = _find_map(name, args.maps_dir)
        if map_path.resolve() in seen_maps:
            raise BadInput(f"--maps names {map_path} twice ({seen_maps[map_path.resolve()]!r} and {name!r})")
        seen_maps[map_path.resolve()] = name
        scens = _find_scens(name, args.scen_dir, args.scen_files, max(args.agents), args.scen_label)
        max_steps = args.max_steps or paper_max_steps(name)
        for n in dict.fromkeys(args.agents):
            settings.append(Setting(name, map_path, n, scens, max_steps, index=len(settings)))
    if check_files:
        try:
            check_settings(settings)
        except (ValueError, OSError) as error:
            raise BadInput(str(error).splitlines()[0]) from None
    return settings


def _check_outputs(args: argparse.Namespace) -> None:
    """Every output can be written now (checked before the first episode, not after the last)."""
    for path, option in ((args.out, "--out"), (args.markdown, "--markdown"), (args.figure, "--figure")):
        if path is not None:
            check_writable(path, option)
    if args.save_paths is not None:
        check_writable(args.save_paths, "--save-paths", folder=True)


# ------------------------------------------------------------------ finished settings, kept as they complete
def progress_path(out: Path) -> Path:
    """The JSON-lines file next to ``--out`` that keeps each finished setting: ``results.json`` ->
    ``results.progress.jsonl``."""
    return out.with_name(f"{out.stem if out.suffix == '.json' else out.name}.progress.jsonl")


def _file_digest(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()[:16]


def _run_identity(args: argparse.Namespace, source: PolicySource) -> dict[str, Any]:
    """What decides a setting's results besides the setting: two runs with the same identity give the same rows."""
    return {
        "policy": args.policy, "policy_sha256": _file_digest(Path(source.spec)) if source.kind == "model" else None,
        "shield": args.shield, "scen_files": args.scen_files, "scen_label": args.scen_label, "max_steps": args.max_steps,
        "seed": args.seed, "deterministic": args.deterministic, "fov_size": args.fov_size,
        "num_neighbors": args.num_neighbors, "heuristic_norm": args.heuristic_norm,
        "vertex_conflicts": args.vertex_conflicts, "maps_dir": str(args.maps_dir) if args.maps_dir else None,
        "scen_dir": str(args.scen_dir) if args.scen_dir else None,
        "save_paths": str(args.save_paths) if args.save_paths else None,
    }


def _read_progress(path: Path) -> tuple[dict[str, Any] | None, dict[tuple[str, int], dict[str, Any]]]:
    """(the run identity, {(map, n_agents): row}) of a progress file; an unfinished last line is ignored."""
    lines = path.read_text().splitlines()
    identity, rows = None, {}
    for number, line in enumerate(lines, start=1):
        try:
            record = json.loads(line)
            if number == 1:
                identity = record["run"]
            else:
                rows[record["row"]["map"], int(record["row"]["n_agents"])] = record["row"]
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as error:
            if number == len(lines) and number > 1:  # cut short by an interruption while it was being written
                break
            raise BadInput(f"{path}:{number}: not a benchmark progress line ({type(error).__name__}); delete the "
                           "file to start afresh") from None
    return identity, rows


class _Progress:
    """Keeps every finished setting at once: its row appended to the progress file, its solutions in --save-paths."""

    def __init__(self, path: Path | None, identity: dict[str, Any], save_paths: Path | None, quiet: bool,
                 kept: dict[tuple[str, int], dict[str, Any]]) -> None:
        self.path, self.save_paths, self.quiet = path, save_paths, quiet
        self.rows: dict[tuple[str, int], dict[str, Any]] = dict(kept)
        self.failed: str | None = None
        if path is not None and not path.is_file():  # a resumed run appends to its file
            self._write({"run": identity}, "w")

    def _write(self, record: dict[str, Any], mode: str = "a") -> None:
        if self.path is None or self.failed:
            return
        try:
            with self.path.open(mode) as handle:
                handle.write(json.dumps(record, separators=(",", ":")) + "\n")
        except OSError as error:
            self.failed = f"cannot write {self.path}: {error.strerror or error}"
            print(f"{PROG}: warning: {self.failed}; finished settings are kept in memory only", file=sys.stderr)

    def __call__(self, row: dict[str, Any]) -> None:
        solutions = row.pop("solutions", [])
        if self.save_paths is not None:
            for solution in solutions:
                name = solution_filename(solution["scen"], solution["n_agents"])
                try:
                    with atomic_file(self.save_paths / name) as temporary:
                        temporary.write_text(json.dumps(solution, separators=(",", ":")) + "\n")
                except OutputError as error:
                    print(f"{PROG}: warning: --save-paths: {error}", file=sys.stderr)
        self.rows[row["map"], row["n_agents"]] = row
        self._write({"row": row})
        if not self.quiet:
            print(f"{row['map']:>24} {row['n_agents']:>3} agents: success {100 * row['success_rate']:5.1f}%, "
                  f"avg step {row['avg_step']:7.2f}, {row['runtime_s']:.3f} s/instance", file=sys.stderr, flush=True)


def _resume(args: argparse.Namespace, identity: dict[str, Any],
            settings: list[Setting]) -> dict[tuple[str, int], dict[str, Any]]:
    """The rows of ``settings`` that the progress file next to --out already holds (with --resume); BadInput when a
    progress file exists without --resume, or holds another run's results."""
    if args.out is None:
        if args.resume:
            raise BadInput("--resume needs --out: the finished settings are kept next to it")
        return {}
    path = progress_path(args.out)
    if not path.is_file():
        if args.resume and not args.quiet:
            print(f"{PROG}: nothing to resume ({path} not found); running every setting", file=sys.stderr)
        return {}
    stored, rows = _read_progress(path)
    if not args.resume:
        raise BadInput(f"{path} holds {len(rows)} finished setting(s) of an earlier run: pass --resume to continue it, "
                       "or delete the file to start afresh")
    if stored != identity:
        differing = [key for key in identity if (stored or {}).get(key) != identity[key]]
        key = differing[0] if differing else "run"
        raise BadInput(f"--resume: {path} holds another run's results ({key} {(stored or {}).get(key)!r} there, "
                       f"{identity.get(key)!r} now); delete it to start afresh")
    kept = {}
    for setting in settings:
        row = rows.get((setting.map_name, setting.n_agents))
        if row is not None and row.get("scen_files") == [p.name for p in setting.scen_paths] \
                and row.get("max_steps") == setting.max_steps:
            kept[setting.map_name, setting.n_agents] = row
    return kept


# ------------------------------------------------------------------ final outputs (each kept elsewhere if it fails)
def _atomic(write: Callable[[Path], object]) -> Callable[[Path], None]:
    """``write`` through a temporary file next to the target, renamed to it at the end."""
    def write_atomically(target: Path) -> None:
        with atomic_file(target) as temporary:
            write(temporary)

    return write_atomically


def _report(args: argparse.Namespace, results: dict[str, list[dict[str, Any]]]) -> bool:
    """Print the table and write --markdown / --figure; False when one of them had to be kept elsewhere."""
    print(format_table(results), end="")
    kept = []
    if args.markdown is not None:
        text = format_table(results, markdown=True)
        kept.append(write_or_keep(PROG, "--markdown", args.markdown, _atomic(lambda target: target.write_text(text))))
    if args.figure is not None:
        figure = args.figure if args.figure.suffix else args.figure.with_suffix(".png")
        kept.append(write_or_keep(PROG, "--figure", figure, _atomic(lambda target: plot_results(results, target))))
    return not any(kept)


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


def _prepare_report(args: argparse.Namespace) -> Callable[[], int]:
    """``--from-json``: the table of earlier runs, --markdown and --figure; nothing runs."""
    if args.out or args.save_paths or args.resume:
        raise BadInput("--from-json only reports: --out, --save-paths and --resume need a run")
    for path, option in ((args.markdown, "--markdown"), (args.figure, "--figure")):
        if path is not None:
            check_writable(path, option)
    if args.figure is not None:
        require_matplotlib()
    results = _load_results(args.from_json)
    return lambda: 0 if _report(args, results) else EXIT_OUTPUT_KEPT


def _prepare(argv: Sequence[str] | None) -> Callable[[], int]:
    """Everything checked before the first episode: outputs, files, instances, the model against the environment, an
    earlier run's progress; the run (or with --from-json the report) to do."""
    args = build_parser().parse_args(argv)
    if args.from_json:
        return _prepare_report(args)
    if not args.policy:
        raise BadInput("--policy is required (a model zip or a baseline name)")
    _check_outputs(args)
    if args.figure is not None:
        require_matplotlib()
    settings = plan_settings(args)
    source: PolicySource = resolve_policy(args.policy, args.shield, args.fov_size, args.num_neighbors,
                                          heuristic_norm=args.heuristic_norm)
    args.heuristic_norm = source.settle_heuristic_norm(args.heuristic_norm)
    env_settings = EnvSettings(args.fov_size, args.num_neighbors, args.heuristic_norm, args.vertex_conflicts)
    if args.deterministic is None:  # models sample by default, baselines break their ties by the seeded rule
        args.deterministic = execution_mode_default(source)
    identity = _run_identity(args, source)
    kept = _resume(args, identity, settings)
    return functools.partial(_run, args, settings, source, env_settings, identity, kept)


def _run(args: argparse.Namespace, settings: list[Setting], source: PolicySource, env_settings: EnvSettings,
         identity: dict[str, Any], kept: dict[tuple[str, int], dict[str, Any]]) -> int:
    """Run the settings not finished yet, then write and print the results; the exit status."""
    todo = [setting for setting in settings if (setting.map_name, setting.n_agents) not in kept]
    if kept and not args.quiet:
        print(f"{PROG}: resuming: {len(kept)} finished setting(s) kept, {len(todo)} to run", file=sys.stderr)
    progress = _Progress(progress_path(args.out) if args.out is not None else None, identity, args.save_paths,
                         args.quiet, kept)
    began = time.perf_counter()
    try:
        run_settings(todo, source, env_settings, args.seed, args.deterministic, args.save_paths is not None,
                     args.workers, progress)
    except KeyboardInterrupt:
        where = f"kept in {progress.path}; run the same command with --resume" if progress.path else "lost (no --out)"
        print(f"{PROG}: interrupted: {len(progress.rows)} finished setting(s) {where}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (ValueError, OSError) as error:
        if progress.path is not None and progress.rows:
            raise BadInput(f"{str(error).splitlines()[0]} ({len(progress.rows)} finished setting(s) kept in "
                           f"{progress.path}; fix it and run again with --resume)") from None
        raise BadInput(str(error)) from None
    rows = [progress.rows[setting.map_name, setting.n_agents] for setting in settings]
    config = {
        "policy": args.policy, "label": source.label, "kind": source.kind, "shield": args.shield,
        "maps": list(args.maps), "agents": list(args.agents), "scen_files": args.scen_files, "scen_label": args.scen_label,
        "max_steps": {name: args.max_steps or paper_max_steps(name) for name in args.maps},
        "seed": args.seed, "seeding": "setting", "deterministic": args.deterministic, "workers": args.workers,
        "maps_dir": str(args.maps_dir) if args.maps_dir else None, "scen_dir": str(args.scen_dir) if args.scen_dir else None,
        "data_dirs": {"maps": sorted({str(s.map_path.resolve().parent) for s in settings}),
                      "scen": sorted({str(p.resolve().parent) for s in settings for p in s.scen_paths})},
        "fov_size": args.fov_size, "num_neighbors": args.num_neighbors, "heuristic_norm": args.heuristic_norm,
        "vertex_conflicts": args.vertex_conflicts, "wall_s": time.perf_counter() - began, "resumed": len(kept),
        "version": _version(),
    }
    written = True
    if args.out is not None:
        document = {"results": rows, "config": config}
        written = write_or_keep(PROG, "--out", args.out, _atomic(lambda target: _write_results(target, document))) is None
        if written and progress.path is not None and progress.failed is None:
            progress.path.unlink(missing_ok=True)
    written &= _report(args, {source.label: rows})
    bad = sum(row["violations"] + row["judge_mismatches"] for row in rows)
    if bad:
        print(f"warning: {bad} invalid or misjudged episode record(s); see 'violations' and 'judge_mismatches'",
              file=sys.stderr)
    return 0 if written else EXIT_OUTPUT_KEPT


def _write_results(target: Path, document: dict[str, Any]) -> None:
    """The --out JSON (one row per setting and the config) into ``target``."""
    target.write_text(json.dumps(document, indent=1) + "\n")


def _version() -> str:
    from sb3_sacha import __version__

    return __version__


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark.

    :param argv: the options (default: ``sys.argv[1:]``)
    :return: 0, 1 when an output had to be kept in a temporary file, 2 (one line on stderr) on bad input, 130 when
        interrupted
    """
    return run_command(PROG, lambda: _prepare(argv))


if __name__ == "__main__":
    sys.exit(main())
