"""``sb3-sacha scen``: seeded random MovingAI scenario files ``{map}-{label}-{k}.scen`` for one or more maps.

    sb3-sacha scen --map den312d --agents 64 --files 25 --seed 0 --out my-scen
    sb3-sacha scen --map random-32-32-10,my.map --agents 32 --files 5 --seed 7 --label test --out my-scen
    sb3-sacha scen --map den312d --agents 64 --planted-pairs 4 --seed 3 --label jams --out my-jams

Starts are distinct and uniform over the free cells, goals distinct and uniform over the free cells of their
start's component; the last column is the single-agent shortest-path length (sb3_sacha.envs.scenarios). With
--planted-pairs N the first 2N agents start face to face in narrow passages, a stress test beyond the paper
(sb3_sacha.envs.jams.PlantedSwaps).
"""

from __future__ import annotations

import argparse
import functools
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from sb3_sacha.cli.options import BadInput, OneLineParser, check_output_folder, non_negative_int, positive_int, run_command
from sb3_sacha.common.atomic import atomic_dir
from sb3_sacha.envs.maps import MAPS_PATH_ENV, ScenarioFile, _map_stem
from sb3_sacha.envs.scenarios import DEFAULT_LABEL, check_label, format_scen, generate_scenarios, scen_filename

__all__ = ["build_parser", "main"]

PROG = "sb3-sacha scen"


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
    parser = OneLineParser(prog=PROG, description=__doc__.splitlines()[0],
                           formatter_class=argparse.RawDescriptionHelpFormatter, epilog="\n".join(__doc__.splitlines()[1:]))
    parser.add_argument("--map", type=_maps, required=True, metavar="NAME[,NAME...]",
                        help=f"map names (looked up in ${MAPS_PATH_ENV}, the cwd, the shipped maps) or .map paths")
    parser.add_argument("--agents", type=positive_int, required=True, help="agents per file")
    parser.add_argument("--files", type=positive_int, default=25, help="files per map (default: 25)")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="non-negative integer seed (default: 0)")
    parser.add_argument("--label", type=_label, default=DEFAULT_LABEL,
                        help=f"file names {{map}}-LABEL-{{k}}.scen (default: {DEFAULT_LABEL})")
    parser.add_argument("--planted-pairs", type=non_negative_int, default=0, metavar="N",
                        help="plant N pairs of agents face to face in narrow passages (default: 0, the paper's protocol)")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder to write (created if missing)")
    parser.add_argument("--force", action="store_true", help="replace files of the same names already in DIR")
    return parser


def _map_stems(maps: list[str]) -> list[str]:
    """The file stems of the maps named by --map; BadInput where two name the same map."""
    stems = [_map_stem(name) for name in maps]
    duplicates = sorted({stem for stem in stems if stems.count(stem) > 1})
    if duplicates:
        raise BadInput(f"--map names the map {duplicates[0]!r} twice")
    return stems


def _generate(args: argparse.Namespace) -> dict[str, list[ScenarioFile]]:
    generated = {}
    for name in args.map:
        try:
            generated[_map_stem(name)] = generate_scenarios(name, args.agents, args.files, args.seed,
                                                                planted_pairs=args.planted_pairs)
        except FileNotFoundError:
            raise BadInput(f"--map {name!r}: map not found (looked in ${MAPS_PATH_ENV}, the cwd and the shipped maps)") \
                from None
        except ValueError as error:
            raise BadInput(f"--map {name!r}: {str(error).splitlines()[0]}") from None
    return generated


def _prepare(argv: Sequence[str] | None) -> Callable[[], int]:
    """The arguments checked and every file generated in memory, refused where it would replace one without --force;
    the writing to do."""
    args = build_parser().parse_args(argv)
    stems = _map_stems(args.map)
    names = {stem: [scen_filename(stem, args.label, k) for k in range(1, args.files + 1)] for stem in stems}
    check_output_folder(args.out, [name for files in names.values() for name in files], args.force)
    return functools.partial(_write, args, _generate(args), names)


def _write(args: argparse.Namespace, generated: dict[str, list[ScenarioFile]], names: dict[str, list[str]]) -> int:
    """Write every file into ``--out`` at once (all or none); the exit status."""
    with atomic_dir(args.out) as staging:
        for stem, scenarios in generated.items():
            for name, scen in zip(names[stem], scenarios):
                (staging / name).write_text(format_scen(scen))
    for stem in generated:
        print(f"wrote {args.files} file(s) {stem}-{args.label}-{{1..{args.files}}}.scen of {args.agents} agents to {args.out}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Generate the scenario files.

    :param argv: the options (default: ``sys.argv[1:]``)
    :return: 0, or 2 (one line on stderr) on bad input or a folder that cannot be written
    """
    return run_command(PROG, lambda: _prepare(argv))


if __name__ == "__main__":
    sys.exit(main())
