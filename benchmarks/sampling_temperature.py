"""The benchmark with a model's sampled actions drawn at a temperature: softmax(logits / TAU) instead of softmax(logits).

    python benchmarks/sampling_temperature.py 0.5 --quiet --policy sacha --out sacha_tau0.5.json [benchmark options]

TAU < 1 sharpens the policy towards its argmax (TAU -> 0), TAU > 1 flattens it; TAU = 1 is the benchmark itself. The
argmax (``--deterministic``) is unchanged. An experiment of docs/results.md ("Execution mode"), not a library option.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np
import torch as th

from sb3_sacha.cli.benchmark import main
from sb3_sacha.sacha.policies import SACHAPolicy


def tempered(tau: float) -> Any:
    """SACHAPolicy.select with its samples drawn from softmax(logits / tau)."""
    argmax = SACHAPolicy.select

    def select(logits: th.Tensor, deterministic: bool | np.ndarray) -> th.Tensor:
        if isinstance(deterministic, np.ndarray) or deterministic:
            return argmax(logits, deterministic)
        return th.distributions.Categorical(logits=logits / tau).sample()

    return staticmethod(select)


if __name__ == "__main__":
    if len(sys.argv) < 2 or not sys.argv[1].replace(".", "", 1).isdigit() or float(sys.argv[1]) <= 0:
        sys.exit("usage: sampling_temperature.py TAU [benchmark options]  (TAU > 0)")
    SACHAPolicy.select = tempered(float(sys.argv[1]))
    sys.exit(main(sys.argv[2:]))
