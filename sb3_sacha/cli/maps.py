"""``sb3-sacha maps``: seeded generated MovingAI map files ``{name}-{k}.map``, a benchmark suite beyond the shipped maps.

    sb3-sacha maps --kind rooms --size 81x65 --files 5 --seed 0 --out my-maps
    sb3-sacha maps --kind random --size 32 --density 0.2 --files 5 --seed 0 --out my-maps
    sb3-sacha scen --map my-maps/rooms-81-65-1.map --agents 64 --files 25 --seed 0 --out my-scen
    sb3-sacha benchmark --policy sacha --maps-dir my-maps --scen-dir my-scen --maps rooms-81-65-1 --agents 64

``rooms`` draws maps of rooms joined by doorways (sb3_sacha.envs.RoomMapSampler, like the game map den312d), every
free cell reachable from every other; ``random`` draws uniformly placed obstacles of the given density (the
paper's training maps). The default name is ``rooms-ROWS-COLS`` or ``random-ROWS-COLS-PERCENT``, MovingAI's style.
"""

from __future__ import annotations

import argparse
import functools
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from sb3_sacha.cli.options import BadInput, OneLineParser, check_output_folder, non_negative_int, positive_int, run_command
from sb3_sacha.common.atomic import atomic_dir
from sb3_sacha.envs.maps import format_map, random_grid
from sb3_sacha.envs.samplers import RoomMapSampler

__all__ = ["build_parser", "main"]

PROG = "sb3-sacha maps"
KINDS = ("rooms", "random")


def _size(text: str) -> tuple[int, int]:
    parts = text.lower().split("x")
    try:
        values = [int(part) for part in parts]
    except ValueError:
        values = []
    if len(values) not in (1, 2) or min(values) < 1:
        raise argparse.ArgumentTypeError(f"expected ROWS or ROWSxCOLS of positive integers, got {text!r}")
    return (values[0], values[-1])


def _density(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 0.0 <= value < 1.0:
        raise argparse.ArgumentTypeError(f"expected a density in [0, 1), got {text!r}")
    return value


def _name(text: str) -> str:
    if not text or any(not (char.isalnum() or char in "-_") for char in text):
        raise argparse.ArgumentTypeError(f"expected letters, digits, '-' or '_', got {text!r}")
    return text


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog=PROG, description=__doc__.splitlines()[0],
                           formatter_class=argparse.RawDescriptionHelpFormatter, epilog="\n".join(__doc__.splitlines()[1:]))
    parser.add_argument("--kind", choices=KINDS, required=True, help="rooms and doorways, or uniform random obstacles")
    parser.add_argument("--size", type=_size, required=True, metavar="ROWSxCOLS", help="map size, e.g. 81x65 or 32")
    parser.add_argument("--density", type=_density, help="obstacle density of --kind random (required there)")
    parser.add_argument("--files", type=positive_int, default=5, help="maps to draw (default: 5)")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="non-negative integer seed (default: 0)")
    parser.add_argument("--name", type=_name, help="file names NAME-{k}.map (default: MovingAI's style, see above)")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder to write (created if missing)")
    parser.add_argument("--force", action="store_true", help="replace files of the same names already in DIR")
    return parser


def _sampler(args: argparse.Namespace) -> tuple[str, Callable[[np.random.Generator], np.ndarray]]:
    """The default file name and the map drawer of the arguments; BadInput where they do not fit together."""
    rows, cols = args.size
    if args.kind == "random":
        if args.density is None:
            raise BadInput("--kind random needs --density")
        return f"random-{rows}-{cols}-{round(100 * args.density)}", lambda rng: random_grid(rows, cols, args.density, rng)
    if args.density is not None:
        raise BadInput("--density applies to --kind random only")
    try:
        return f"rooms-{rows}-{cols}", RoomMapSampler((rows, cols))
    except ValueError as error:
        raise BadInput(f"--size {rows}x{cols}: {error}") from None


def _prepare(argv: Sequence[str] | None) -> Callable[[], int]:
    """The arguments checked and every map drawn in memory, refused where it would replace a file without --force;
    the writing to do."""
    args = build_parser().parse_args(argv)
    default_name, draw = _sampler(args)
    name = args.name or default_name
    files = [f"{name}-{k}.map" for k in range(1, args.files + 1)]
    check_output_folder(args.out, files, args.force)
    rngs = np.random.default_rng(args.seed).spawn(args.files)
    maps = {file: format_map(draw(rng)) for file, rng in zip(files, rngs)}
    return functools.partial(_write, args.out, maps, name)


def _write(out: Path, maps: dict[str, str], name: str) -> int:
    """Write every map into ``out`` at once (all or none); the exit status."""
    with atomic_dir(out) as staging:
        for file, text in maps.items():
            (staging / file).write_text(text)
    print(f"wrote {len(maps)} map(s) {name}-{{1..{len(maps)}}}.map to {out}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Generate the map files.

    :param argv: the options (default: ``sys.argv[1:]``)
    :return: 0, or 2 (one line on stderr) on bad input or a folder that cannot be written
    """
    return run_command(PROG, lambda: _prepare(argv))


if __name__ == "__main__":
    sys.exit(main())
