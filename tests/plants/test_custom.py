"""The public plant API: a scenario names a plant of the user's own by import path."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import elsync
from elsync.errors import InputError

ROOT = Path(__file__).parents[2]
EXAMPLES = ROOT / "examples"


@pytest.fixture
def on_path(monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))


@pytest.mark.parametrize(("model", "message"), [
    ("nope_module_xyz:fn", r"'follower.plant.model': cannot import 'nope_module_xyz' for the plant"),
    ("custom_plant:nope", r"'follower.plant.model': 'custom_plant' has no callable 'nope'"),
    ("custom_plant", r"'follower.plant.model': must be one of cybership2, planar2, puma560, urdf, or the import"),
    ("custom_plant:SCENARIO", r"has no callable 'SCENARIO'"),
])  # fmt: skip
def test_a_bad_import_path_is_one_sentence_naming_the_field(on_path, model, message):
    with pytest.raises(InputError, match=message):
        elsync.load_scenario("paper/nominal", {"follower.plant": model})


def test_bad_options_and_a_wrong_return_are_refused(on_path, tmp_path, monkeypatch):
    with pytest.raises(InputError, match=r"custom_plant:pan_tilt\(\{\"bogus\": 1\}\) failed: TypeError"):
        elsync.load_scenario("paper/nominal", {"follower.plant": {"model": "custom_plant:pan_tilt",
                                                                    "options": {"bogus": 1}}})  # fmt: skip
    (tmp_path / "notaplant.py").write_text("def make():\n    return 42\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(InputError, match="notaplant:make must return an elsync.plants.ELPlant, got int"):
        elsync.load_scenario("paper/nominal", {"follower.plant": "notaplant:make"})
    with pytest.raises(InputError, match="'follower.plant.options': for a plant of your own"):
        elsync.load_scenario("paper/nominal", {"follower.plant.options": {"a": 1}})


def test_a_ship_scenario_refuses_a_plant_of_other_dimension(on_path):
    with pytest.raises(InputError, match="the plants must have the same number of DOFs"):
        elsync.load_scenario("paper/nominal", {"follower.plant": "custom_plant:pan_tilt"})


def test_the_example_plant_runs_both_schemes_outside_the_repository(tmp_path):
    """examples/custom_plant.py from another folder: the pan-tilt head satisfies P1-P3, and both
    schemes hold it near the leader's angles; the control model's lighter camera leaves the
    tilt a standing error of about its gravity torque error over the stiffness."""
    env = {**os.environ, "PYTHONPATH": ""}
    out = subprocess.run([sys.executable, str(EXAMPLES / "custom_plant.py")], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=600)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "properties P1-P3 hold" in out.stdout
    regions = dict(re.findall(r"^  (\w+)\s+error region (\S+) rad", out.stdout, re.M))
    assert set(regions) == {"kinematic", "dynamic"}
    gravity_error = 0.1 * 9.81 * 0.05 / 4.0  # Δm g l / Kp [rad]
    for r in regions.values():
        assert 0.3 * gravity_error < float(r) < 3 * gravity_error


def test_a_station_needs_a_heading_on_every_follower(on_path):
    pan_tilt = {"leader.plant": "custom_plant:pan_tilt", "leader.reference.kind": "hold", "leader.x0": [0.0, 0.0],
                "follower.plant": "custom_plant:pan_tilt", "control_model": {"model": "custom_plant:pan_tilt"},
                "leader.controller": {"Kp": 1.0, "Kd": 1.0}}  # fmt: skip
    gains = {"schemes.kinematic.gains": {k: 1.0 for k in ("L1", "L2", "lam", "Kp", "Kd")},
             "schemes.dynamic.gains": {k: 1.0 for k in ("L1", "L2", "lam", "Kp", "Kd")}}  # fmt: skip
    with pytest.raises(InputError, match="'followers.1.separation': a lateral station needs a heading"):
        elsync.load_scenario("paper/nominal", {**pan_tilt, **gains, "followers": [
            {"name": "a", "x0": [0.0, 0.0]}, {"name": "b", "x0": [0.1, 0.0], "separation": 0.5}]})  # fmt: skip


def test_a_scenario_with_options_that_are_not_bare_keys_reads_back(tmp_path, monkeypatch):
    """A run carries its scenario as TOML: an option named "max speed" or "a.b" was written bare,
    and the file did not parse (or read as a nested table)."""
    import tomllib

    (tmp_path / "anyship.py").write_text("from elsync.plants.vessel import cybership2\n\n\n"
                                         "def make(**options):\n    return cybership2()\n")  # fmt: skip
    monkeypatch.syspath_prepend(str(tmp_path))
    options = {"max speed": 1.0, "a.b": "x", "plain_key-1": 2}
    sc = elsync.load_scenario("paper/nominal", {"follower.plant": {"model": "anyship:make", "options": options}})
    assert tomllib.loads(sc.to_toml())["follower"]["plant"]["options"] == options
    (tmp_path / "s.toml").write_text(sc.to_toml())
    assert elsync.load_scenario(tmp_path / "s.toml").data() == sc.data()
