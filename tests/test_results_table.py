"""benchmarks/results_table.py: the markdown tables of docs/results.md."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from results_table import best_learned, card_table, table  # noqa: E402


def row(map_name: str, n_agents: int, success: float, avg_step: float) -> dict:
    return {"map": map_name, "n_agents": n_agents, "success_rate": success, "avg_step": avg_step}


def test_a_setting_below_the_papers_best_learned_method_is_starred_and_counted_with_its_ratio_to_pibt() -> None:
    best = best_learned("den312d", 64)
    assert best is not None
    pibt = {("den312d", 64): row("den312d", 64, 1.0, best / 2)}
    runs = [("fast", {("den312d", 64): row("den312d", 64, 1.0, best - 1)}),
            ("slow", {("den312d", 64): row("den312d", 64, 0.5, best + 1)})]
    text = table(runs, pibt)
    assert f"{best - 1:.1f} *" in text and f"{best + 1:.1f} *" not in text
    assert "* fast: average step below the paper's best learned method in 1 of 1 settings" in text
    assert "* slow: average step below the paper's best learned method in 0 of 1 settings" in text
    assert f"| {(best - 1) / (best / 2):.2f} |" in text


def test_maps_outside_table_ii_get_no_comparison_with_the_paper() -> None:
    runs = [("model", {("rooms-81-65-1", 64): row("rooms-81-65-1", 64, 0.4, 200.0)})]
    text = table(runs, {("rooms-81-65-1", 64): row("rooms-81-65-1", 64, 1.0, 100.0)})
    assert best_learned("rooms-81-65-1", 64) is None
    assert "| — | 1.00 | 100.0 | 0.40 | 200.0 | 2.00 |" in text
    assert "paper's best learned method in" not in text


def test_the_card_layout_has_one_success_and_step_cell_per_run_with_pibt_first() -> None:
    best = best_learned("warehouse-10-20-10-2-1", 64)
    assert best is not None
    pibt = {("warehouse-10-20-10-2-1", 64): row("warehouse-10-20-10-2-1", 64, 0.52, 295.9)}
    runs = [("sampled", {("warehouse-10-20-10-2-1", 64): row("warehouse-10-20-10-2-1", 64, 0.84, best - 10)}),
            ("argmax", {("warehouse-10-20-10-2-1", 64): row("warehouse-10-20-10-2-1", 64, 0.0, 512.0)})]
    lines = card_table(runs, pibt).splitlines()
    assert lines[0] == "| map | agents | paper best learned | PIBT | sampled | argmax |"
    assert lines[2] == f"| warehouse | 64 | {best:.1f} | 0.52 / 295.9 | 0.84 / {best - 10:.1f} **\\*** | 0.00 / 512.0 |"
    assert lines[-2:] == ["* sampled: 1 settings below the paper's best learned",
                          "* argmax: 0 settings below the paper's best learned"]
