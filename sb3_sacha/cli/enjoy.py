"""``sb3-sacha enjoy``: roll out a trained SACHA model with rl-baselines3-zoo; it takes rl_zoo3's enjoy.py arguments.

    sb3-sacha enjoy --algo sacha --env POMAPF-v0 -f logs -n 200 --no-render
    sb3-sacha enjoy --algo sacha --env POMAPF-v0 -f logs --load-last-checkpoint --env-kwargs num_agents:8

(or ``python -m sb3_sacha.cli.enjoy ...``). Defaults: ``--algo sacha``, ``--env POMAPF-v0``, ``-f logs``. Rendering
prints the text map (agents ``A..``, goals ``a..``); with one instance (``--n-envs 1``) each episode's reward (agent 0's
return) and the success rate are printed.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from sb3_sacha.cli.rl_zoo import run_zoo
from sb3_sacha.envs.registration import RANDOM_ENV_ID
from sb3_sacha.zoo.manager import enjoy_patches

__all__ = ["PROG", "main"]

PROG = "sb3_sacha.enjoy"  # rl-zoo's name of the script, in its usage lines and in the error line


def main(argv: Sequence[str] | None = None) -> int:
    """Roll out a trained model with rl_zoo3's enjoy (``--algo sacha``, ``--env POMAPF-v0``, ``-f logs`` by default).

    :param argv: rl_zoo3's enjoy.py arguments (default: ``sys.argv[1:]``)
    :return: the exit status; 2 (one line on stderr) on bad input
    """
    return run_zoo(PROG, enjoy_patches, argv, lambda _: {("--env",): RANDOM_ENV_ID, ("-f", "--folder"): "logs"})


if __name__ == "__main__":
    sys.exit(main())
