"""The ``sb3-sacha`` command (also ``python -m sb3_sacha`` or ``python -m sb3_sacha.cli``): every tool of the package.

Each command is a module of this package with a ``main(argv)`` function (``python -m sb3_sacha.cli.demo`` runs one
alone); they share :mod:`sb3_sacha.cli.options` (the parser, argument types, common options and the one error
policy). This dispatcher only picks the module, so ``sb3-sacha COMMAND --help`` shows that command's own options.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

__all__ = ["COMMANDS", "build_parser", "main"]

PROG = "sb3-sacha"

# command -> one-line description shown by --help; the module is sb3_sacha.cli.<command>
COMMANDS: dict[str, str] = {
    "train": "train SACHA / SACHA(C) with rl-zoo's train.py arguments (configs in zoo_configs/)",
    "enjoy": "roll out a trained model with rl-zoo's enjoy.py arguments",
    "benchmark": "the paper's evaluation protocol on MovingAI maps (Table II / Fig. 2)",
    "render": "draw an episode of a policy as a GIF, PNG or SVG (like the paper's Fig. 1)",
    "demo": "the shipped model plans on a MovingAI map beside PIBT and greedy (--train: train one)",
    "scen": "seeded random MovingAI scenario files {map}-{label}-{k}.scen for maps",
    "maps": "seeded generated MovingAI maps {name}-{k}.map: rooms and doorways, or random obstacles",
}

EPILOG = """examples:
  sb3-sacha demo
  sb3-sacha train --algo sacha --env POMAPF-v0 -n 100000 -f logs
  sb3-sacha benchmark --policy sacha --maps random-32-32-10 --agents 4,8
  sb3-sacha benchmark --policy logs/sacha/POMAPF-v0_1/POMAPF-v0.zip --shield pibt
  sb3-sacha benchmark --policy pibt --maps-dir my-maps --scen-dir my-scen
  sb3-sacha render --policy sacha --map den312d --agents 16 --out episode.gif
  sb3-sacha scen --map den312d --agents 64 --files 25 --seed 0 --out my-scen
  sb3-sacha maps --kind rooms --size 81x65 --files 5 --seed 0 --out my-maps

Run 'sb3-sacha COMMAND --help' for the options of one command."""


def build_parser() -> argparse.ArgumentParser:
    """The parser behind ``sb3-sacha --help`` (the commands parse their own arguments)."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="SACHA (Lin & Ma, RA-L 2023) for partially observable multi-agent path finding, on Stable-Baselines3.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="store_true", help="print the package version and exit")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, description in COMMANDS.items():
        commands.add_parser(name, help=description, add_help=False)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Dispatch to the command's module.

    :param argv: ``COMMAND [OPTIONS]`` (default: ``sys.argv[1:]``)
    :return: the exit status
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        build_parser().print_help()
        return 0
    if argv[0] == "--version":
        from sb3_sacha import __version__

        print(__version__)
        return 0
    if argv[0] not in COMMANDS:
        from sb3_sacha.cli.options import UsageError, report

        return report(PROG, UsageError(f"unknown command {argv[0]!r}; choose from {', '.join(COMMANDS)}"))
    module = importlib.import_module(f"{__name__}.{argv[0]}")
    result = module.main(argv[1:])
    return result if isinstance(result, int) else 0
