"""The follower over a real UDP socket on loopback, bounded in time."""

import time

import numpy as np

import elsync
from elsync.udp import free_port, serve_follower, udp_loop


def test_udp_loop_holds_its_rate_and_synchronizes():
    stats = udp_loop("paper/nominal", "kinematic", seconds=3.0, rate=100.0)
    assert stats.samples == 301
    assert stats.rate_hz > 95.0
    assert stats.on_time >= 0.95 * stats.samples, stats
    assert stats.late + stats.lost + stats.on_time == stats.samples
    assert stats.error_end < 0.25 * stats.error_start  # the follower closes in on the leader
    if stats.on_time == stats.samples:  # nothing lost: exactly the sampled-data simulation
        ds = elsync.run("paper/nominal", scheme="kinematic", t_end=3.0, **{"follower.sampled": True})
        e = (ds.follower_position - ds.coordination_target).isel(time=-1).sel(dof=["x", "y"])
        assert abs(float(np.linalg.norm(e)) - stats.error_end) < 1e-9


def test_follower_server_stops_by_itself_when_nobody_talks():
    t0 = time.monotonic()
    result = serve_follower("paper/nominal", "kinematic", free_port(), rate=100.0, idle_timeout=0.5)
    assert result == {"answered": 0, "measurement_gaps": 0}
    assert time.monotonic() - t0 < 10
