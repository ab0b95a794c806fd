"""The blocks around the schemes (measurement, wild points, separation, wave filter, saturation,
current, force) against their definitions on recorded runs, and against what each block must
do physically or geometrically."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.stats import norm

import elsync
from elsync.plants import cybership2
from elsync.scenario import load_scenario
from elsync.sim.blocks import current, saturate, separation_offset, wave_filter_rates
from elsync.sim.cf import per_dof
from elsync.sim.run import exogenous_samples

pytestmark = pytest.mark.mutation


def _samples(ds, stream: str) -> np.ndarray:
    return exogenous_samples(int(ds.attrs["seed"]), ds.time.size - 1)[stream]


@pytest.mark.parametrize("who", ["leader", "follower"])
def test_measurement_is_position_plus_wave_motion_plus_the_seeded_noise(who):
    """Eq. (64) on the recorded signals: ``y − x = a sin(ω t) + σ n_k`` with ``n_k`` the seeded
    stream's k-th sample, exactly (the per-step input is the sample of that step)."""
    sc = load_scenario("paper/noise", {"t_end": 3.0})
    ds = elsync.run(sc, scheme="dynamic", seed=4)
    t = ds.time.values
    n = sc.noise
    wave = np.outer(np.sin(n.frequency * t), np.broadcast_to(n.amplitude, (3,)))
    residual = (per_dof(ds, f"{who}_position_measured") - per_dof(ds, f"{who}_position")).values - wave
    np.testing.assert_allclose(residual, n.std * _samples(ds, f"noise.{who}"), rtol=0, atol=1e-14)


def test_wild_points_are_outliers_of_the_given_magnitude_at_the_given_rate():
    """A wild point of ``±magnitude`` (the sign of its own standard normal sample ``u``) where
    ``|u|`` exceeds the two-sided quantile of the probability: at exactly those steps."""
    sc = load_scenario("paper/noise-wild", {"t_end": 20.0})
    ds = elsync.run(sc, scheme="kinematic", seed=2)
    n = sc.noise
    t = ds.time.values
    base = np.outer(np.sin(n.frequency * t), np.broadcast_to(n.amplitude, (3,))) + n.std * _samples(ds, "noise.leader")
    outlier = (per_dof(ds, "leader_position_measured") - per_dof(ds, "leader_position")).values - base
    u = _samples(ds, "wild.leader")
    wild = np.abs(u) > norm.isf(n.wild_probability / 2)
    assert 0 < wild.sum() < 0.5 * wild.size
    np.testing.assert_allclose(outlier[wild], n.wild_magnitude * np.sign(u[wild]), rtol=0, atol=1e-12)
    np.testing.assert_allclose(outlier[~wild], 0, atol=1e-12)


def test_separation_puts_the_follower_to_starboard():
    """``d > 0`` is starboard: to the right of the leader looking along its heading. With the
    north–east axes a leader heading north has starboard east, heading east has it south; in
    general the station is ``x_m + d (−sin ψm, cos ψm, 0)``."""
    np.testing.assert_allclose(np.asarray(separation_offset(0.0, 2.0)).ravel(), [0, 2, 0], atol=1e-15)
    np.testing.assert_allclose(np.asarray(separation_offset(np.pi / 2, 2.0)).ravel(), [-2, 0, 0], atol=1e-15)
    d = 1.5
    ds = elsync.run("paper/nominal", scheme="kinematic", t_end=60.0, **{"follower.separation": d})
    psi = per_dof(ds, "leader_position").values[:, 2]
    offset = (per_dof(ds, "coordination_target") - per_dof(ds, "leader_position")).values
    np.testing.assert_allclose(offset, d * np.c_[-np.sin(psi), np.cos(psi), 0 * psi], atol=1e-12)
    # the follower takes the station: in the leader's body frame it sits at sway +d, surge 0
    rel = (per_dof(ds, "follower_position") - per_dof(ds, "leader_position")).sel(time=slice(40, 60)).values
    c, s = np.cos(psi[-rel.shape[0]:]), np.sin(psi[-rel.shape[0]:])
    surge, sway = c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]
    assert np.abs(sway - d).max() < 0.1 and np.abs(surge).max() < 0.15


def test_wave_filter_is_a_unit_gain_second_order_low_pass():
    """``ż = v, v̇ = ω² (u − z) − 2ζω v``: ``H(s) = ω² / (s² + 2ζω s + ω²)``, so unit gain at
    DC, gain ``1/(2ζ)`` and phase −90° at ω, −40 dB a decade far above; poles of natural
    frequency ω and damping ζ."""
    omega, zeta = 0.8, 0.35
    u, z, v = ca.SX.sym("u"), ca.SX.sym("z"), ca.SX.sym("v")
    zdot, vdot = wave_filter_rates(u, z, v, omega, zeta)
    f = ca.vertcat(zdot, vdot)
    A = np.asarray(ca.evalf(ca.jacobian(f, ca.vertcat(z, v))))
    B = np.asarray(ca.evalf(ca.jacobian(f, u))).ravel()
    assert np.asarray(ca.evalf(ca.substitute(f, ca.vertcat(u, z, v), ca.DM.zeros(3)))).ravel().tolist() == [0, 0]

    def H(s: complex) -> complex:
        return (np.linalg.solve(s * np.eye(2) - A, B))[0]

    assert H(0) == pytest.approx(1.0, abs=1e-14)
    assert abs(H(1j * omega)) == pytest.approx(1 / (2 * zeta), rel=1e-12)
    assert np.angle(H(1j * omega)) == pytest.approx(-np.pi / 2, abs=1e-12)
    assert abs(H(1j * 1e3 * omega)) == pytest.approx(1e-6, rel=1e-5)
    poles = np.linalg.eigvals(A)
    assert np.prod(poles).real == pytest.approx(omega**2) and np.sum(poles).real == pytest.approx(-2 * zeta * omega)


def test_saturation_clips_each_actuator_to_its_own_limit():
    tau = saturate(ca.DM([3.0, -3.0, 0.5, -0.2]), ca.DM([1.0, 2.0, 1.0, 0.2]))
    assert np.asarray(tau).ravel().tolist() == [1.0, -2.0, 0.5, -0.2]


def test_current_rate_is_the_time_derivative_of_the_current():
    t = ca.SX.sym("t")
    vc, rate = current(t, ca.DM([0.1, -0.2, 0.0]), ca.DM([0.1, 0.05, 0.02]), 0.3)
    for tk in (0.0, 1.3, 7.7):
        exact = np.asarray(ca.evalf(ca.substitute(ca.jacobian(vc, t), t, tk))).ravel()
        np.testing.assert_allclose(np.asarray(ca.evalf(ca.substitute(rate, t, tk))).ravel(), exact, atol=1e-15)
    np.testing.assert_allclose(np.asarray(ca.evalf(ca.substitute(vc, t, 0.0))).ravel(), [0.1, -0.2, 0.0], atol=0)


def test_force_is_bias_plus_sinusoid_plus_the_seeded_white_noise():
    """Eq. (63) on the recorded force: ``w − b − a sin(ω t) = σ n_k``, the seeded stream, exactly."""
    sc = load_scenario("paper/force", {"t_end": 5.0})
    ds = elsync.run(sc, scheme="kinematic", seed=4)
    f = sc.disturbances.force
    expected = np.asarray(f.bias) + np.outer(np.sin(f.frequency * ds.time.values), np.broadcast_to(f.amplitude, (3,)))
    np.testing.assert_allclose(per_dof(ds, "force").values - expected, f.std * _samples(ds, "force.white"),
                               rtol=0, atol=1e-14)  # fmt: skip


def test_a_ship_drifting_with_the_current_feels_no_hydrodynamic_force():
    """With the current ``V_c`` constant and the ship moving with it (``ν = Rᵀ V_c``, no yaw
    rate) the relative velocity is zero: no damping or added-mass force, so ``ν̇ = 0``. With a
    changing current the water accelerates the added mass: ``(M_RB + M_A) ν̇ = M_A ν̇_c``."""
    ship = cybership2()
    x = ca.DM([1.0, 2.0, 0.7])
    R = np.asarray(ca.evalf(ship.J(x)))
    Vc = np.array([0.15, -0.1, 0.0])
    nu = ca.DM(R.T @ Vc)
    _, nu_dot = ship.forward(x, nu, ca.DM.zeros(3), current=ca.DM(Vc), current_rate=ca.DM.zeros(3))
    np.testing.assert_allclose(np.asarray(ca.evalf(nu_dot)).ravel(), 0, atol=1e-15)
    rate = np.array([0.02, 0.03, 0.0])
    _, nu_dot = ship.forward(x, nu, ca.DM.zeros(3), current=ca.DM(Vc), current_rate=ca.DM(rate))
    p = ship.params
    expected = np.linalg.solve(p.M_RB() + p.M_A(), p.M_A() @ (R.T @ rate))
    np.testing.assert_allclose(np.asarray(ca.evalf(nu_dot)).ravel(), expected, atol=1e-14)
