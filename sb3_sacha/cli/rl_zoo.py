"""What ``sb3-sacha train`` and ``sb3-sacha enjoy`` share: rl_zoo3's own script, SACHA's defaults, the error policy."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager
from typing import Any

from sb3_sacha.cli.options import LATE_ERRORS, run_command
from sb3_sacha.sacha.safe_load import ModelFileError
from sb3_sacha.zoo.cli import check_zoo_argv, given_options, run_zoo_script
from sb3_sacha.zoo.config import ZooConfigError

__all__ = ["ZOO_ERRORS", "run_zoo", "with_defaults"]

#: what rl-zoo's run raises for a bad config or model file, found before training: reported as bad input
ZOO_ERRORS = (ZooConfigError, ModelFileError)


def _dest(flags: tuple[str, ...]) -> str:
    return flags[-1].lstrip("-").replace("-", "_")


def with_defaults(argv: Sequence[str], defaults: Callable[[str], dict[tuple[str, ...], str]]) -> list[str]:
    """``argv`` behind the default of every option it does not give (abbreviations count as given).

    :param argv: the user's arguments
    :param defaults: the algorithm (``--algo``, default ``sacha``) -> {flag spellings of an option: its default}
    :return: ``[flag, value, ..., *argv]``
    """
    algo = given_options(argv, ("--algo",))["algo"] or "sacha"
    options = {("--algo",): algo, **defaults(algo)}
    given = given_options(argv, *options)
    added = [item for flags, value in options.items() if given[_dest(flags)] is None for item in (flags[0], value)]
    return [*added, *argv]


def run_zoo(prog: str, patches: Callable[[], AbstractContextManager[Any]], argv: Sequence[str] | None,
            defaults: Callable[[str], dict[tuple[str, ...], str]]) -> int:
    """Check the arguments (:func:`~sb3_sacha.zoo.cli.check_zoo_argv`), then run the rl_zoo3 script ``patches`` yields.

    :param prog: the script's name (its ``sys.argv[0]`` and the error line's)
    :param patches: makes the context manager that yields the patched script
    :param argv: the user's arguments (default: ``sys.argv[1:]``)
    :param defaults: SACHA's defaults of the script's options, as :func:`with_defaults` takes them
    :return: the script's exit status; 2 (one line on stderr) on bad input or a bad config or model file
    """
    full = with_defaults(sys.argv[1:] if argv is None else argv, defaults)

    def prepare() -> Callable[[], int]:
        check_zoo_argv(full, prog)
        return functools.partial(run_zoo_script, patches(), prog, full)

    return run_command(prog, prepare, late_errors=(*LATE_ERRORS, *ZOO_ERRORS))
