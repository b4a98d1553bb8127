"""``sb3-sacha train``: train SACHA / SACHA(C) with rl-baselines3-zoo; it takes rl_zoo3's train.py arguments.

    sb3-sacha train --algo sacha --env POMAPF-v0 -n 300000 -f logs --save-freq 50000 --save-replay-buffer
    sb3-sacha train --algo sacha_c --env POMAPF-Curriculum-v0 -tb logs/tb
    sb3-sacha train --algo sacha -i logs/sacha/POMAPF-v0_1/rl_model_50000_steps.zip -n 250000
    sb3-sacha train --algo sacha -optimize --n-trials 20 --sampler tpe --pruner median -n 50000

(or ``python -m sb3_sacha.cli.train ...``). Defaults: ``--algo sacha``, ``--env POMAPF-v0``, ``-conf`` the shipped
``<algo>.yml`` (``sb3_sacha/data/zoo_configs``, the same files as ``zoo_configs/``). The run lands in rl-zoo's layout
(``<folder>/<algo>/<ENV>_<id>/<ENV>.zip``, ``<ENV>/config.yml``, ``rl_model_<steps>_steps.zip``). See docs/training.md.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from sb3_sacha.cli.rl_zoo import run_zoo
from sb3_sacha.envs.registration import RANDOM_ENV_ID
from sb3_sacha.zoo.config import default_config
from sb3_sacha.zoo.manager import train_patches

__all__ = ["PROG", "main"]

PROG = "sb3_sacha.train"  # rl-zoo's name of the script, in its usage lines and in the error line


def _defaults(algo: str) -> dict[tuple[str, ...], str]:
    return {("--env",): RANDOM_ENV_ID, ("-conf", "--conf-file"): str(default_config(algo))}


def main(argv: Sequence[str] | None = None) -> int:
    """Run rl_zoo3's training (``--algo sacha``, ``--env POMAPF-v0`` and the algorithm's shipped config by default).

    :param argv: rl_zoo3's train.py arguments (default: ``sys.argv[1:]``)
    :return: the exit status; 2 (one line on stderr) on bad input
    """
    return run_zoo(PROG, train_patches, argv, _defaults)


if __name__ == "__main__":
    sys.exit(main())
