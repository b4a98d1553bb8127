"""benchmarks/results_table.py: the markdown tables of docs/results.md."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from results_table import best_learned, table  # noqa: E402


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
