"""Scenarios: validated TOML descriptions of a run."""

from elsync.scenario.schema import Scenario, load_scenario, packaged_scenarios

__all__ = ["Scenario", "load_scenario", "packaged_scenarios"]
