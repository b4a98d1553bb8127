"""Average the weights of two models of one architecture (a "model soup", Wortsman et al., ICML 2022).

    python benchmarks/average_models.py --first sacha --second benchmarks/runs/sacha_mixed_beta01/checkpoint.zip \
        --weight 0.5 --out /tmp/sacha_soup.zip

The saved model is the first one (its settings, optimisers and counters) with every floating-point tensor of its
policy replaced by ``(1 - weight) * first + weight * second``. It is meant for two phases of one run, e.g. a model
and its continuation on another pool, whose weights lie close enough for their average to be a model of its own;
it is measured like any other (``sb3-sacha benchmark --policy OUT``), never trusted unmeasured.
"""

from __future__ import annotations

import argparse

import torch as th
from warm_start import resolve_model

from sb3_sacha import SACHA


def average_state(first: dict[str, th.Tensor], second: dict[str, th.Tensor], weight: float) -> dict[str, th.Tensor]:
    """``(1 - weight) * first + weight * second`` for each floating-point tensor; other tensors are the first's.

    :param first: a policy's ``state_dict``.
    :param second: another policy's ``state_dict`` with the same keys and shapes.
    :param weight: the second model's share, in [0, 1].
    """
    if not 0.0 <= weight <= 1.0:
        raise ValueError(f"weight must lie in [0, 1], got {weight!r}")
    if first.keys() != second.keys():
        raise ValueError(f"the two policies differ in their parameters: {sorted(set(first) ^ set(second))[:5]}")
    averaged = {}
    for key, tensor in first.items():
        if tensor.shape != second[key].shape:
            raise ValueError(f"parameter {key!r}: shapes {tuple(tensor.shape)} and {tuple(second[key].shape)} differ")
        averaged[key] = (1.0 - weight) * tensor + weight * second[key] if tensor.is_floating_point() else tensor.clone()
    return averaged


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--first", required=True, help="a model zip or a shipped model's name (its settings are kept)")
    parser.add_argument("--second", required=True, help="a model zip or a shipped model's name")
    parser.add_argument("--weight", type=float, default=0.5, help="the second model's share of every weight")
    parser.add_argument("--out", required=True, help="the averaged model's zip")
    args = parser.parse_args()
    if not 0.0 <= args.weight <= 1.0:
        parser.error(f"--weight must lie in [0, 1], got {args.weight}")
    first, second = SACHA.load(resolve_model(args.first), device="cpu"), SACHA.load(resolve_model(args.second), device="cpu")
    first.policy.load_state_dict(average_state(first.policy.state_dict(), second.policy.state_dict(), args.weight))
    first.save(args.out)
    print(f"saved {args.out}: {1 - args.weight:g} x {args.first} + {args.weight:g} x {args.second}")


if __name__ == "__main__":
    main()
