"""Summarise benchmark runs against the paper and PIBT: the markdown tables of docs/results.md.

    python benchmarks/results_table.py --pibt benchmarks/results/pibt.json \
        "SACHA + PIBT warm start, sampled=benchmarks/results/sacha_sampled.json" \
        "SACHA + PIBT warm start, argmax=benchmarks/results/sacha_argmax.json" > table.md

For every run (``LABEL=FILE.json``, a ``sb3-sacha benchmark --out`` file) and setting it prints the success rate
and the average step per agent, marks a setting whose average step is below the paper's best learned method
(PRIMAL, DHC, DCC, SACHA, SACHA(C) in Table II) with ``*``, and counts those settings; beside it PIBT's figures and
the ratio of the run's average step to PIBT's. ``--cards`` prints the model cards' layout instead: one column per run
(PIBT's first), each cell ``success / average step``, with the same marks and counts.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from sb3_sacha.evaluation.paper import map_label, paper_avg_step

LEARNED = ("PRIMAL", "DHC", "DCC", "SACHA", "SACHA(C)")
STAR = " **\\***"  # the model cards' mark: a bold, escaped asterisk


def load(path: Path) -> dict[tuple[str, int], dict]:
    return {(row["map"], int(row["n_agents"])): row for row in json.loads(path.read_text())["results"]}


def best_learned(map_name: str, n_agents: int) -> float | None:
    paper = paper_avg_step(map_name, n_agents)
    return min(paper[name] for name in LEARNED) if paper else None


def ordered_settings(runs: list[tuple[str, dict]]) -> list[tuple[str, int]]:
    """Every (map, agents) of the runs: Table II's maps in its order first, then the others by name, agents rising."""
    order = {name: i for i, name in enumerate(("random-32-32-10", "random-64-64-10", "den312d", "warehouse-10-20-10-2-1"))}
    return sorted({key for _, rows in runs for key in rows}, key=lambda k: (order.get(k[0], 99), k[0], k[1]))


def table(runs: list[tuple[str, dict]], pibt: dict | None) -> str:
    settings = ordered_settings(runs)
    header = ["map", "agents", "paper best learned"]
    if pibt:
        header += ["PIBT success", "PIBT avg step"]
    for label, _ in runs:
        header += [f"{label}: success", "avg step", "÷ PIBT" if pibt else ""]
    lines = ["| " + " | ".join(h for h in header if h) + " |", "|" + "---|" * len([h for h in header if h])]
    wins = [0] * len(runs)
    for map_name, n in settings:
        best = best_learned(map_name, n)
        cells = [map_label(map_name), str(n), f"{best:.1f}" if best is not None else "—"]
        base = pibt.get((map_name, n)) if pibt else None
        if pibt:
            cells += [f"{base['success_rate']:.2f}", f"{base['avg_step']:.1f}"] if base else ["—", "—"]
        for k, (_, rows) in enumerate(runs):
            row = rows.get((map_name, n))
            if row is None:
                cells += ["—", "—"] + (["—"] if pibt else [])
                continue
            won = best is not None and row["avg_step"] < best
            wins[k] += won
            cells += [f"{row['success_rate']:.2f}", f"{row['avg_step']:.1f}{' *' if won else ''}"]
            if pibt:
                cells.append(f"{row['avg_step'] / base['avg_step']:.2f}" if base else "—")
        lines.append("| " + " | ".join(cells) + " |")
    compared = [sum(1 for key in settings if key in rows and best_learned(*key) is not None) for _, rows in runs]
    summary = [f"* {label}: average step below the paper's best learned method in {wins[k]} of {compared[k]} settings"
               for k, (label, _) in enumerate(runs) if compared[k]]  # none on maps outside Table II
    return "\n".join(lines + ([""] + summary if summary else [])) + "\n"


def card_table(runs: list[tuple[str, dict]], pibt: dict | None) -> str:
    """The model cards' layout: one ``success / avg step`` cell per run and setting (PIBT's column first)."""
    settings = ordered_settings(runs)
    header = ["map", "agents", "paper best learned"] + (["PIBT"] if pibt else []) + [label for label, _ in runs]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    wins, compared = [0] * len(runs), [0] * len(runs)
    for map_name, n in settings:
        best = best_learned(map_name, n)
        cells = [map_label(map_name), str(n), f"{best:.1f}" if best is not None else "—"]
        if pibt:
            base = pibt.get((map_name, n))
            cells.append(f"{base['success_rate']:.2f} / {base['avg_step']:.1f}" if base else "—")
        for k, (_, rows) in enumerate(runs):
            row = rows.get((map_name, n))
            if row is None:
                cells.append("—")
                continue
            won = best is not None and row["avg_step"] < best
            wins[k] += won
            compared[k] += best is not None
            cells.append(f"{row['success_rate']:.2f} / {row['avg_step']:.1f}" + (STAR if won else ""))
        lines.append("| " + " | ".join(cells) + " |")
    summary = [f"* {label}: {wins[k]} settings below the paper's best learned" for k, (label, _) in enumerate(runs)
               if compared[k]]
    return "\n".join(lines + ([""] + summary if summary else [])) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", help="LABEL=FILE.json")
    parser.add_argument("--pibt", type=Path, help="PIBT's benchmark JSON")
    parser.add_argument("--cards", action="store_true", help="the model cards' layout: success / avg step per cell")
    args = parser.parse_args()
    runs = []
    for spec in args.runs:
        label, sep, path = spec.rpartition("=")
        if not sep:
            parser.error(f"expected LABEL=FILE.json, got {spec!r}")
        runs.append((label, load(Path(path))))
    print((card_table if args.cards else table)(runs, load(args.pibt) if args.pibt else None), end="")


if __name__ == "__main__":
    main()
