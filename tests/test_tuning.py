"""Gain tuning: CMA-ES improves the objective and keeps the gain conditions; gains files."""

import pytest
from typer.testing import CliRunner

from elsync.analysis.tuning import gains_overrides
from elsync.cli import app
from elsync.errors import InputError


def test_tune_improves_the_objective_and_the_tuned_gains_pass_check(tmp_path):
    runner = CliRunner()
    out = tmp_path / "gains.toml"
    res = runner.invoke(app, ["tune", "paper/nominal", "--scheme", "kinematic", "--generations", "4",
                              "--out", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    overrides = gains_overrides(str(out))
    assert set(overrides) == {f"schemes.kinematic.gains.{k}" for k in ("L1", "L2", "lam", "Kp", "Kd")}
    from elsync.analysis.tuning import Weights, _measures, evaluate
    from elsync.scenario import load_scenario

    limited = load_scenario("paper/nominal", {"saturation.enabled": True})
    ref = _measures(limited, "kinematic")
    shipped = {"L1": 0.6, "L2": 0.5, "lam": 1.0, "Kp": 20.0, "Kd": 20.0}
    tuned = {k.rsplit(".", 1)[1]: v for k, v in overrides.items()}
    before, _ = evaluate(limited, "kinematic", shipped, ref, Weights())
    after, info = evaluate(limited, "kinematic", tuned, ref, Weights())
    assert before == pytest.approx(2.0) and after < before and "fails" not in info
    res = runner.invoke(app, ["check", "paper/nominal", "--scheme", "kinematic", "--samples", "30",
                              "--gains", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["run", "paper/nominal", "--gains", str(out), "--out", str(tmp_path / "run"),
                              "--set", "t_end=30"])  # fmt: skip
    assert res.exit_code == 0, res.output


def test_bad_gains_file_refused(tmp_path):
    bad = tmp_path / "g.toml"
    bad.write_text("x = 1\n")
    with pytest.raises(InputError, match=r"has no \[schemes.<scheme>.gains\] table"):
        gains_overrides(str(bad))
