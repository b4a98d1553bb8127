"""What every command shares: its parser, the argument types, the common options and the one error policy.

The error policy (:func:`run_command`): a command first checks its whole input (arguments, files, the policy
against the environment, that every output can be written) and only then works. A known exception raised while
checking ends the command with one line ``PROG: error: MESSAGE`` on stderr and exit status :data:`EXIT_BAD_INPUT`;
during the work only the failures the work reports on purpose (:class:`BadInput`, an unwritable output) are
reported so, anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import NoReturn, TypeVar

from sb3_sacha.common.atomic import OutputError, keep_in_temp
from sb3_sacha.envs.config import DEFAULT_VERTEX_CONFLICTS, HEURISTIC_NORMS, VERTEX_CONFLICT_RULES
from sb3_sacha.evaluation.policies import SHIELDS

__all__ = [
    "EXIT_BAD_INPUT",
    "EXIT_INTERRUPTED",
    "EXIT_OUTPUT_KEPT",
    "KNOWN_ERRORS",
    "LATE_ERRORS",
    "BadInput",
    "OneLineParser",
    "UsageError",
    "add_env_options",
    "add_policy_options",
    "agent_index",
    "int_list",
    "map_name_list",
    "non_negative_int",
    "positive_float",
    "positive_int",
    "report",
    "run_command",
    "write_or_keep",
]

T = TypeVar("T")

EXIT_BAD_INPUT = 2  # bad input: one line on stderr, nothing run, nothing written
EXIT_OUTPUT_KEPT = 1  # an output could not be written where asked; its content was kept in a temporary file
EXIT_INTERRUPTED = 130  # Ctrl-C

#: what checking the input may raise: reported as one line with EXIT_BAD_INPUT
KNOWN_ERRORS: tuple[type[Exception], ...] = (ValueError, OSError, ImportError)


class BadInput(ValueError):
    """A user error, reported as one line on stderr with exit status :data:`EXIT_BAD_INPUT`."""


class UsageError(BadInput):
    """A bad option or option value; its line points to ``--help``."""


#: what the work may raise and is reported the same way (anything else keeps its traceback)
LATE_ERRORS: tuple[type[Exception], ...] = (BadInput, OutputError)


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors are :class:`UsageError` (one line, no usage block) for the policy."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(message)


def error_line(error: BaseException) -> str:
    """The first line of ``error``'s message, or its type's name when it has none."""
    text = str(error)
    return text.splitlines()[0] if text else type(error).__name__


def report(prog: str, error: BaseException) -> int:
    """Print ``PROG: error: MESSAGE`` on stderr (a :class:`UsageError` points to ``PROG --help``); EXIT_BAD_INPUT.

    :param prog: the command, e.g. ``sb3-sacha benchmark``
    :param error: the exception whose first line is the message
    :return: :data:`EXIT_BAD_INPUT`
    """
    hint = f" (see {prog} --help)" if isinstance(error, UsageError) else ""
    print(f"{prog}: error: {error_line(error)}{hint}", file=sys.stderr)
    return EXIT_BAD_INPUT


def run_command(prog: str, prepare: Callable[[], Callable[[], T]], late_errors: tuple[type[Exception], ...] = LATE_ERRORS,
                exit_on_error: bool = False) -> T | int:
    """The error policy of every command: check everything, then work.

    :param prog: the command, named in the error line
    :param prepare: parses and checks the input (nothing written, nothing run) and returns the work to do
    :param late_errors: the exceptions of the work reported as bad input too (those a check inside the work raises)
    :param exit_on_error: raise ``SystemExit(EXIT_BAD_INPUT)`` instead of returning it (a command whose result is
        not an exit status)
    :return: the work's result, or :data:`EXIT_BAD_INPUT` after one line on stderr
    """
    work: Callable[[], T] | None = None
    try:
        work = prepare()
        return work()
    except KNOWN_ERRORS as error:
        if work is not None and not isinstance(error, late_errors):
            raise
        status = report(prog, error)
    if exit_on_error:
        raise SystemExit(status)
    return status


def write_or_keep(prog: str, option: str, path: Path, write: Callable[[Path], None]) -> Path | None:
    """``write(path)`` (which writes atomically); when that fails, into a temporary file, named in one line on stderr.

    :param prog: the command, named in the line
    :param option: the option of the output (``--out``)
    :param path: where the output was asked for
    :param write: writes the output to the path it is given
    :return: None when ``path`` was written, else the temporary file that holds the output
    """
    try:
        write(path)
        return None
    except OSError as error:
        kept = keep_in_temp(write, path, prefix=f"{prog.replace(' ', '-')}-")
        reason = str(error) if isinstance(error, OutputError) else f"cannot write {path}: {error.strerror or error}"
        print(f"{prog}: error: {option}: {reason}; kept in {kept}", file=sys.stderr)
        return kept


def check_output_folder(out: Path, names: Iterable[str], force: bool, option: str = "--out") -> None:
    """Refuse, before any work, an output folder that is a file or already holds one of ``names`` (without ``force``).

    :param out: the folder to be written (created later if missing)
    :param names: the file names the command will write into it
    :param force: whether files of these names may be replaced
    :param option: the option that named the folder, for the message
    :raises BadInput: naming the option and the first clash
    """
    if out.exists() and not out.is_dir():
        raise BadInput(f"{option} {out} exists and is not a folder")
    clashes = [name for name in names if (out / name).exists()]
    if clashes and not force:
        raise BadInput(f"{option} {out} already holds {clashes[0]} ({len(clashes)} file(s) of this run); "
                       "pass --force to replace them")


# ------------------------------------------------------------------ argument types: one message per kind of bad value
def _integer_at_least(text: str, low: int, what: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """An integer >= 1."""
    return _integer_at_least(text, 1, "a positive integer")


def non_negative_int(text: str) -> int:
    """An integer >= 0."""
    return _integer_at_least(text, 0, "a non-negative integer")


def agent_index(text: str) -> int:
    """An integer >= 0 naming an agent."""
    return _integer_at_least(text, 0, "an agent index (0, 1, ...)")


def positive_float(text: str) -> float:
    """A finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def int_list(text: str) -> list[int]:
    """Comma-separated positive integers, duplicates dropped (``4,4`` is one setting)."""
    return list(dict.fromkeys(positive_int(part) for part in text.split(",") if part.strip()))


def map_name_list(text: str) -> list[str]:
    """Comma-separated map names without ``.map``, duplicates dropped (``m,m.map`` is one map)."""
    names = [part.strip() for part in text.split(",") if part.strip()]
    return list(dict.fromkeys(name[: -len(".map")] if name.endswith(".map") else name for name in names))


# ------------------------------------------------------------------ options of the commands that run a policy
def add_policy_options(parser: argparse.ArgumentParser, seed_help: str) -> None:
    """``--shield``, ``--seed`` and ``--deterministic`` / ``--stochastic`` (default: the policy's own mode).

    :param parser: the command's parser
    :param seed_help: what ``--seed`` seeds in this command
    """
    parser.add_argument("--shield", choices=SHIELDS, help="make the policy's actions collision-free with PIBT (CS-PIBT); "
                                                         "pibt_swap: PIBT with LaCAM*'s swap operation; "
                                                         "pibt_patient: an agent that stood still off its goal "
                                                         "plans by distance on the next step; pibt_swap_patient: both; "
                                                         "pibt_eager: an agent off its goal waits only when no move is "
                                                         "left to it; pibt_swap_patient_eager: all three; "
                                                         "*_led: the agent of the highest priority off its goal "
                                                         "plans by distance, as PIBT's leader (pibt_led4: the four "
                                                         "highest; pibt_led4_half: as many, at most half of the "
                                                         "agents off their goals)")
    parser.add_argument("--seed", type=non_negative_int, default=0, help=seed_help)
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--deterministic", dest="deterministic", action="store_true", default=None,
                      help="a model takes its most probable actions (the argmax)")
    mode.add_argument("--stochastic", dest="deterministic", action="store_false",
                      help="a model samples its actions, seeded by --seed (the default for models; docs/evaluation.md)")


def add_env_options(parser: argparse.ArgumentParser) -> None:
    """``--max-steps`` and the observation settings a model must match (``--fov-size``, ``--num-neighbors``,
    ``--heuristic-norm``), and ``--vertex-conflicts``.

    :param parser: the command's parser
    """
    parser.add_argument("--max-steps", type=positive_int, help="step limit (default: the paper's, 256; 512 on warehouse)")
    parser.add_argument("--fov-size", type=positive_int, default=9, help="field of view L, must match the model (default: 9)")
    parser.add_argument("--num-neighbors", type=positive_int, default=3,
                        help="observation slots K, must match the model (default: 3)")
    parser.add_argument("--heuristic-norm", choices=HEURISTIC_NORMS, default=None,
                        help="heuristic channel normalisation, must match the model's training (default: the one the "
                             "model records, else relative)")
    parser.add_argument("--vertex-conflicts", choices=VERTEX_CONFLICT_RULES, default=DEFAULT_VERTEX_CONFLICTS,
                        help="who enters a cell several agents move into (docs/environment.md; default: %(default)s)")
