"""The error budget of the seed paper's octant scan (``magtwin budget``).

* ``monte_carlo``: ``error_budget``, the Monte Carlo over simulated benches;
* ``report``: the budget for people (summary keys, per-source table, figure, Markdown).

``SOURCES`` (the error sources of a real bench with their values, ranges and references) lives with the bench
it describes, ``calibration.bench.sources``, and is here too. ``calibration.budget`` was the Monte Carlo's module
until 0.3: its names are still here.
"""
from __future__ import annotations

from twin.core.lazy import lazy_names

__getattr__, __dir__, __all__ = lazy_names(__name__, {
    "calibration.bench.sources": ("SOURCES", "Source"),
    "calibration.budget.monte_carlo": ("ScanPoses", "octant_poses", "paper_arc", "BenchErrors", "simulate_bench",
                                       "noise_model", "monte_carlo", "error_statistics", "BudgetState",
                                       "error_budget", "match_paper", "MODE_BIN_DEG", "SITUATIONS"),
    "calibration.budget.report": ("budget_summary", "budget_table", "budget_figure", "budget_report"),
})
