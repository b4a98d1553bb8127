"""Widen a model's convolutions without changing what it computes (function-preserving growth, as Net2Net).

    python benchmarks/widen_model.py --model sacha --channels 64 --out /tmp/sacha_wide64.zip
    python benchmarks/warm_start.py --out RUN --init /tmp/sacha_wide64.zip --teacher sacha --pool mixed --beta 0.2 \
        --learning-rate 1e-4 --hours 0.75

The saved model has the same settings as ``--model`` except the slot encoders' ``channels`` (actor, its target and
anchor copies, both critics): every weight of the model is copied into the leading block of its wider tensor, the new
channels keep the fresh network's random weights into them, and every weight *from* a new channel into an old unit
is zero. The old units therefore see exactly what they saw, and the new channels reach the outputs only once training
moves those zero weights: the widened model's actions equal the model's until it is trained. The flattened layer
after the convolutions reads its input channel by channel (``nn.Flatten`` of (C, H, W)), so the old channels'
inputs are its leading columns. The optimisers start afresh. It is the experiment of docs/results.md, "A wider
encoder": whether the ``compact`` network's width is what limits the doorway crowds.
"""

from __future__ import annotations

import argparse
import copy

import torch as th
from warm_start import resolve_model

from sb3_sacha import SACHA


def widen_state(old: dict[str, th.Tensor], new: dict[str, th.Tensor]) -> dict[str, th.Tensor]:
    """The ``new`` state dict with ``old`` copied into the leading block of every tensor, new-to-old weights zeroed.

    :param old: a policy's ``state_dict``.
    :param new: the ``state_dict`` of the same policy with wider slot encoders (freshly initialised); only tensors
        of the slot encoders (keys holding ``encoder.``) may differ in shape, and none may be narrower.
    :return: a state dict of ``new``'s shapes whose network computes ``old``'s outputs.
    """
    if old.keys() != new.keys():
        raise ValueError(f"the two policies differ in their parameters: {sorted(set(old) ^ set(new))[:5]}")
    widened = {}
    for key, fresh in new.items():
        before = old[key]
        if before.shape == fresh.shape:
            widened[key] = before.clone()
            continue
        if "encoder." not in key or before.dim() != fresh.dim() or any(b > f for b, f in zip(before.shape, fresh.shape)):
            raise ValueError(f"parameter {key!r}: cannot widen {tuple(before.shape)} to {tuple(fresh.shape)}")
        tensor = fresh.clone()
        if tensor.dim() >= 2:  # (out, in, ...): old outputs read nothing from new inputs
            tensor[: before.shape[0], before.shape[1]:] = 0.0
        tensor[tuple(slice(0, size) for size in before.shape)] = before
        widened[key] = tensor
    return widened


def widen_model(model: SACHA, channels: int) -> SACHA:
    """``model`` with its slot encoders widened to ``channels`` in place (the same actions until trained).

    :param model: a SACHA model.
    :param channels: the new convolution width, at least the model's.
    """
    kwargs = copy.deepcopy(model.policy_kwargs)
    extractor = dict(kwargs.get("features_extractor_kwargs") or {})
    current = int(model.policy.features_extractor_kwargs["channels"])
    if channels < current:
        raise ValueError(f"channels must be at least the model's {current}, got {channels}")
    extractor["channels"] = channels
    kwargs["features_extractor_kwargs"] = extractor
    wider = model.policy_class(model.observation_space, model.action_space, model.lr_schedule, **kwargs).to(model.device)
    wider.load_state_dict(widen_state(model.policy.state_dict(), wider.state_dict()))
    wider.set_training_mode(model.policy.training)
    model.policy, model.policy_kwargs = wider, kwargs
    model._create_aliases()
    return model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", required=True, help="a model zip or a shipped model's name")
    parser.add_argument("--channels", type=int, required=True, help="the slot encoders' new convolution width")
    parser.add_argument("--out", required=True, help="the widened model's zip")
    args = parser.parse_args()
    model = SACHA.load(resolve_model(args.model), device="cpu")
    try:
        widen_model(model, args.channels)
    except ValueError as error:
        parser.error(f"--channels {args.channels}: {error}")
    model.save(args.out)
    actor = sum(parameter.numel() for parameter in model.policy.actor.parameters())
    print(f"saved {args.out}: {args.model} with {args.channels} channels (actor {actor:,} parameters)")


if __name__ == "__main__":
    main()
