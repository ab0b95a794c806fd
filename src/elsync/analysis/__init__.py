"""Metrics of runs."""

from elsync.analysis.metrics import coordination_metrics

__all__ = ["coordination_metrics"]
