"""``sb3-sacha scen``: seeded random MovingAI scenario files ``{map}-{label}-{k}.scen`` for one or more maps.

    sb3-sacha scen --map den312d --agents 64 --files 25 --seed 0 --out my-scen
    sb3-sacha scen --map random-32-32-10,my.map --agents 32 --files 5 --seed 7 --label test --out my-scen

Starts are distinct and uniform over the free cells, goals distinct and uniform over the free cells of their
start's component; the last column is the single-agent shortest-path length (sb3_sacha.envs.scenarios).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

from sb3_sacha.common.atomic import atomic_dir
from sb3_sacha.envs.maps import MAPS_PATH_ENV, ScenarioFile, _map_stem
from sb3_sacha.envs.scenarios import DEFAULT_LABEL, check_label, format_scen, generate_scenarios, scen_filename

__all__ = ["build_parser", "main"]

EXIT_BAD_INPUT = 2
PROG = "sb3-sacha scen"


class BadInput(ValueError):
    """A user error reported as one line on stderr with exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse that raises BadInput (one line, no usage block) instead of exiting."""

    def error(self, message: str) -> NoReturn:
        raise BadInput(message)


def _whole(minimum: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}")
        return value

    return parse


def _label(text: str) -> str:
    try:
        return check_label(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _maps(text: str) -> list[str]:
    names = [part.strip() for part in text.split(",") if part.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"expected at least one map name or path, got {text!r}")
    return names


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter,
                     epilog="\n".join(__doc__.splitlines()[1:]))
    parser.add_argument("--map", type=_maps, required=True, metavar="NAME[,NAME...]",
                        help=f"map names (looked up in ${MAPS_PATH_ENV}, the cwd, the shipped maps) or .map paths")
    parser.add_argument("--agents", type=_whole(1), required=True, help="agents per file")
    parser.add_argument("--files", type=_whole(1), default=25, help="files per map (default: 25)")
    parser.add_argument("--seed", type=_whole(0), default=0, help="non-negative integer seed (default: 0)")
    parser.add_argument("--label", type=_label, default=DEFAULT_LABEL,
                        help=f"file names {{map}}-LABEL-{{k}}.scen (default: {DEFAULT_LABEL})")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder to write (created if missing)")
    parser.add_argument("--force", action="store_true", help="replace files of the same names already in DIR")
    return parser


def _generate(args: argparse.Namespace) -> dict[str, list[ScenarioFile]]:
    stems = [_map_stem(name) for name in args.map]
    duplicates = sorted({stem for stem in stems if stems.count(stem) > 1})
    if duplicates:
        raise BadInput(f"--map names the map {duplicates[0]!r} twice")
    generated = {}
    for name in args.map:
        try:
            generated[_map_stem(name)] = generate_scenarios(name, args.agents, args.files, args.seed)
        except FileNotFoundError:
            raise BadInput(f"--map {name!r}: map not found (looked in ${MAPS_PATH_ENV}, the cwd and the shipped maps)") \
                from None
        except ValueError as error:
            raise BadInput(f"--map {name!r}: {str(error).splitlines()[0]}") from None
    return generated


def _run(args: argparse.Namespace) -> int:
    out: Path = args.out
    if out.exists() and not out.is_dir():
        raise BadInput(f"--out {out} exists and is not a folder")
    generated = _generate(args)
    names = {stem: [scen_filename(stem, args.label, k) for k in range(1, args.files + 1)] for stem in generated}
    clashes = [out / name for files in names.values() for name in files if (out / name).exists()]
    if clashes and not args.force:
        raise BadInput(f"--out {out} already holds {clashes[0].name} ({len(clashes)} file(s) of this run); "
                       "pass --force to replace them")
    with atomic_dir(out) as staging:
        for stem, scenarios in generated.items():
            for name, scen in zip(names[stem], scenarios):
                (staging / name).write_text(format_scen(scen))
    for stem in generated:
        print(f"wrote {args.files} file(s) {stem}-{args.label}-{{1..{args.files}}}.scen of {args.agents} agents to {out}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Generate the scenario files; 0 on success, 2 (with one line on stderr) on bad input."""
    try:
        args = build_parser().parse_args(argv)
        return _run(args)
    except (BadInput, OSError) as error:
        message = str(error).splitlines()[0] if str(error) else type(error).__name__
        print(f"{PROG}: error: {message}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
