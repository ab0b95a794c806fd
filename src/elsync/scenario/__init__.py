"""Scenarios: validated TOML descriptions of a run."""

from elsync.scenario.schema import (
    FollowerView,
    Scenario,
    apply_overrides,
    keyword_overrides,
    load_scenario,
    packaged_scenarios,
    parse_value,
    scheme_table,
)

__all__ = ["FollowerView", "Scenario", "apply_overrides", "keyword_overrides", "load_scenario",
           "packaged_scenarios", "parse_value", "scheme_table"]  # fmt: skip
