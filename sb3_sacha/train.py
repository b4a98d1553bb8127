"""Train SACHA / SACHA(C) with rl-baselines3-zoo: ``python -m sb3_sacha.train`` takes rl_zoo3's train.py arguments.

    python -m sb3_sacha.train --algo sacha --env POMAPF-v0 -n 300000 -f logs --save-freq 50000 --save-replay-buffer
    python -m sb3_sacha.train --algo sacha_c --env POMAPF-Curriculum-v0 -tb logs/tb
    python -m sb3_sacha.train --algo sacha -i logs/sacha/POMAPF-v0_1/rl_model_50000_steps.zip -n 250000
    python -m sb3_sacha.train --algo sacha -optimize --n-trials 20 --sampler tpe --pruner median -n 50000

Defaults: ``--algo sacha``, ``--env POMAPF-v0``, ``-conf`` the shipped ``<algo>.yml`` (``sb3_sacha/data/zoo_configs``,
the same files as ``zoo_configs/``). The run lands in rl-zoo's layout
(``<folder>/<algo>/<ENV>_<id>/<ENV>.zip``, ``<ENV>/config.yml``, ``rl_model_<steps>_steps.zip``). See docs/training.md.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from sb3_sacha.envs.registration import RANDOM_ENV_ID
from sb3_sacha.zoo.cli import given_options, run_zoo_script
from sb3_sacha.zoo.config import default_config
from sb3_sacha.zoo.manager import train_patches


def main(argv: Sequence[str] | None = None) -> int:
    """Run rl_zoo3's training with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    given = given_options(argv, ("--algo",), ("--env",), ("-conf", "--conf-file"))
    algo = given["algo"] or "sacha"
    defaults = [] if given["algo"] else ["--algo", algo]
    defaults += [] if given["env"] else ["--env", RANDOM_ENV_ID]
    defaults += [] if given["conf_file"] else ["-conf", str(default_config(algo))]
    return run_zoo_script(train_patches(), "sb3_sacha.train", [*defaults, *argv])


if __name__ == "__main__":
    sys.exit(main())
