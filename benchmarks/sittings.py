"""Shared by the long training scripts: an atomic checkpoint and one CSV line per checkpoint, for runs in sittings."""

from __future__ import annotations

import argparse
import csv
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback


class SittingCallback(BaseCallback):
    """Call :meth:`checkpoint` every ``interval_s`` seconds of wall clock and once at ``deadline``, then stop; a run
    that ends before its deadline (its agent-steps done) checkpoints once more at its end.

    :param out: the run's folder.
    :param interval_s: seconds between checkpoints.
    :param deadline: ``time.time()`` at which this sitting ends.
    :param wall_offset: wall-clock seconds of the earlier sittings (``model.wall_clock_s``).
    """

    def __init__(self, out: Path, interval_s: float, deadline: float, wall_offset: float) -> None:
        super().__init__()
        self.out, self.interval_s, self.deadline, self.wall_offset = out, interval_s, deadline, wall_offset
        self.started = self.last = time.time()
        self.saved_at: int | None = None  # num_timesteps of the last checkpoint

    def wall(self, now: float) -> float:
        """Wall-clock seconds of the whole run at ``now``."""
        return round(self.wall_offset + now - self.started, 1)

    def _on_step(self) -> bool:
        now = time.time()
        done = now >= self.deadline
        if now - self.last >= self.interval_s or done:
            self.last = now
            self.checkpoint(now)
            self.saved_at = self.model.num_timesteps
        return not done

    def _on_training_end(self) -> None:
        if self.saved_at != self.model.num_timesteps:  # the last steps are not in a checkpoint yet
            self.checkpoint(time.time())
            self.saved_at = self.model.num_timesteps

    def checkpoint(self, now: float) -> None:
        raise NotImplementedError


class RefillFirst(BaseCallback):
    """No gradient step until the replay buffer holds ``rows`` agent rows collected by the policy itself.

    A resumed sitting starts with an empty buffer (it is not saved), and SB3 trains from its first vector step once
    ``num_timesteps`` is past ``learning_starts``: the first gradient steps would sample a few hundred rows of the same
    few steps. Random warm-up actions (``learning_starts``) would fill it with what the policy does not do; this
    callback holds ``gradient_steps`` at 0 while the policy's own rollouts fill it, then restores it.

    :param rows: agent rows to collect first (0: train at once, as SB3 does).
    """

    def __init__(self, rows: int) -> None:
        super().__init__()
        self.rows = int(rows)
        self.gradient_steps: int | None = None

    def _on_training_start(self) -> None:
        if self.rows > 0:
            self.gradient_steps, self.model.gradient_steps = self.model.gradient_steps, 0

    def _on_step(self) -> bool:
        if self.gradient_steps is None:
            return True
        rows = self.model.replay_buffer.size() * self.model.n_envs
        if rows >= self.rows:
            self.model.gradient_steps, self.gradient_steps = self.gradient_steps, None
            print(f"replay buffer refilled with {rows} rows", flush=True)
        return True

    def _on_training_end(self) -> None:
        if self.gradient_steps is not None:  # the sitting ended before the buffer was full
            self.model.gradient_steps, self.gradient_steps = self.gradient_steps, None


def set_threads(threads: int) -> None:
    """Use ``threads`` threads in torch and in the compiled (numba) environment kernels.

    Numba's parallel kernels otherwise keep one worker per core, which competes with every other job on the machine.
    """
    import torch as th

    th.set_num_threads(threads)
    try:
        import numba
    except ImportError:
        return
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))


def open_sitting(args: argparse.Namespace, make_env: Callable[[int], Any]) -> tuple[Path, Any, Any | None]:
    """Start a sitting: threads, the run's folder, its environment and, when ``OUT/checkpoint.zip`` exists, the model
    resumed from it (else None). A resumed sitting seeds its environment anew, so it does not replay the first
    sitting's episodes.

    :param args: the parsed :func:`sitting_parser` options.
    :param make_env: builds the run's environment from a seed.
    :return: the checkpoint path, the environment and the resumed model or None.
    """
    from sb3_sacha import SACHA

    set_threads(args.threads)
    args.out.mkdir(parents=True, exist_ok=True)
    checkpoint = args.out / "checkpoint.zip"
    resuming = checkpoint.exists()
    env = make_env(args.seed + int(time.time()) % 10_000 if resuming else args.seed)
    return checkpoint, env, SACHA.load(checkpoint, env=env) if resuming else None


def sitting_heuristic_norm(given: str | None, out: Path, model_file: str | Path | None) -> str:
    """The heuristic normalisation of a sitting's environment: ``given`` when named, else the one recorded by the
    run's checkpoint (``out/checkpoint.zip``) or, on a first sitting, by ``model_file`` (the model it starts from),
    else ``"relative"``. A given one that differs from the model's is refused when the model loads."""
    from sb3_sacha.evaluation.policies import PolicySource

    source = out / "checkpoint.zip" if (out / "checkpoint.zip").exists() else model_file
    if source is None:
        return given or "relative"
    return PolicySource(str(source), "model").settle_heuristic_norm(given)  # loads the model only when not given


def save_checkpoint(model: Any, out: Path, wall_s: float) -> Path:
    """Save ``model`` (policy, optimisers, counters, ``wall_clock_s``) to ``out/checkpoint.zip`` through a temp name."""
    model.wall_clock_s = wall_s
    tmp = out / "checkpoint.tmp.zip"
    model.save(tmp)
    os.replace(tmp, out / "checkpoint.zip")
    return out / "checkpoint.zip"


def append_row(path: Path, fields: Sequence[str], row: dict[str, Any]) -> None:
    """Append ``row`` to the CSV ``path`` (with a header when the file is new) and print it as one line."""
    new = not path.exists()
    with path.open("a", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(fields))
        if new:
            writer.writeheader()
        writer.writerow(row)
    print(" ".join(f"{key}={value}" for key, value in row.items()), flush=True)


def sitting_parser(doc: str) -> argparse.ArgumentParser:
    """The options every long run takes: its folder, the policy, this sitting's hours, checkpoints, threads, seed."""
    parser = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True, help="the run's folder (checkpoint, CSV); resumed if present")
    parser.add_argument("--policy", default="AttnPolicy", choices=("AttnPolicy", "AttnCommPolicy"))
    parser.add_argument("--hours", type=float, default=2.5, help="wall-clock budget of this sitting")
    parser.add_argument("--checkpoint-minutes", type=float, default=10.0)
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--seed", type=int, default=0)
    return parser
