"""Run one of rl_zoo3's scripts with the zoo patches applied, after checking what rl-zoo would only find late."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from contextlib import AbstractContextManager
from typing import Any

from sb3_sacha.zoo.config import ZooConfigError


def given_options(argv: Sequence[str], *options: tuple[str, ...]) -> dict[str, str | None]:
    """The values of ``options`` (each a tuple of flag spellings) in ``argv``, None where absent; abbreviations work."""
    parser = argparse.ArgumentParser(add_help=False)
    for flags in options:
        parser.add_argument(*flags, dest=flags[-1].lstrip("-").replace("-", "_"), default=None)
    known, _ = parser.parse_known_args(list(argv))
    return vars(known)


#: options of rl_zoo3's scripts whose ``key:value`` items rl-zoo evaluates as Python expressions
DICT_OPTIONS = (("--env-kwargs",), ("--eval-env-kwargs",), ("-params", "--hyperparams"))


def check_zoo_argv(argv: Sequence[str], prog: str) -> None:
    """ZooConfigError (one line) for what rl-zoo would only find late or with a traceback: ``-n`` below 1, a
    ``key:value`` item of ``--env-kwargs`` / ``--eval-env-kwargs`` / ``-params`` that is not ``key:<Python literal>``,
    a ``-i`` that is not a SACHA zip the safe loader can load."""
    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    parser.add_argument("-n", "--n-timesteps", dest="n_timesteps", default=None)
    parser.add_argument("--env", default=None)  # so that --env is not read as a prefix of --env-kwargs
    parser.add_argument("-i", "--trained-agent", dest="trained_agent", default=None)
    for flags in DICT_OPTIONS:
        parser.add_argument(*flags, dest=flags[-1].lstrip("-").replace("-", "_"), nargs="+", default=None)
    known, _ = parser.parse_known_args(list(argv))
    if known.n_timesteps is not None:
        try:
            steps = int(known.n_timesteps)
        except ValueError:
            steps = None
        if steps is not None and steps < 1:
            raise ZooConfigError(f"-n {known.n_timesteps}: the number of agent-steps must be a positive integer")
    for flags in DICT_OPTIONS:
        for item in getattr(known, flags[-1].lstrip("-").replace("-", "_")) or ():
            key, colon, value = item.partition(":")
            if not colon or not key.isidentifier():
                raise ZooConfigError(f"{flags[0]} {item}: expected key:value, e.g. gamma:0.99")
            try:
                eval(value, {}, {})  # noqa: S307 - rl-zoo evaluates these values itself; this only checks they read
            except Exception as error:  # noqa: BLE001 - any failure is reported in one line
                raise ZooConfigError(f"{flags[0]} {item}: cannot read the value {value!r} ({type(error).__name__}: "
                                     f"{error}); values are Python literals, e.g. {key}:0.99 or {key}:'text'") from None
    if known.trained_agent:
        from sb3_sacha.sacha.safe_load import ModelFileError, check_model_file

        if not known.trained_agent.endswith(".zip"):
            raise ZooConfigError(f"-i {known.trained_agent}: expected a model .zip (rl-zoo's checkpoints and final models)")
        try:
            check_model_file(known.trained_agent, fields=False)  # the fields once the config is known (the manager)
        except ModelFileError as error:
            raise ZooConfigError(f"-i: {error}") from None


def run_zoo_script(patches: AbstractContextManager[Any], prog: str, argv: Sequence[str]) -> int:
    """Run the rl_zoo3 script that ``patches`` yields (it parses ``sys.argv``) with ``argv``.

    A bad config or model file raises (``sb3-sacha train`` / ``enjoy`` report it under their error policy, see
    :mod:`sb3_sacha.cli.options`); run :func:`check_zoo_argv` first.

    :param patches: the context manager that yields the patched script
    :param prog: the script's ``sys.argv[0]``
    :param argv: the script's arguments
    :return: the script's exit status
    """
    saved = sys.argv
    sys.argv = [prog, *argv]
    try:
        with patches as script:
            script()
    except SystemExit as exit_:
        return exit_.code if isinstance(exit_.code, int) else int(exit_.code is not None)
    finally:
        sys.argv = saved
    return 0


__all__ = ["DICT_OPTIONS", "check_zoo_argv", "given_options", "run_zoo_script"]
