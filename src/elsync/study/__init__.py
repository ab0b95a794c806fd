"""The paper's Section 4 study and the robot cases as data: cases, run records, summaries and
the comparisons generated from them (the figures and report: :mod:`elsync.report`)."""

from elsync.study.paper import (
    BASELINES,
    CASES,
    SCHEMES,
    baseline_comparison,
    comparison,
    filter_comparison,
    match_regions,
    summarize,
)

__all__ = [
    "BASELINES",
    "CASES",
    "SCHEMES",
    "baseline_comparison",
    "comparison",
    "filter_comparison",
    "match_regions",
    "summarize",
]
