"""The deployable follower under real timing: a plant-simulator process and a controller
process exchanging measurements and forces over UDP at a fixed rate.

Packets (network byte order): plant → follower ``!Id9d`` = sequence number, t, measured leader
position, measured follower position, follower velocity; follower → plant ``!I3d`` = the same
sequence number and τ. The plant waits for sample k's τ until 80 % of the period has passed:
later it counts as *late* (and is used for the next step only if nothing newer came), never is
*lost*; either way the last τ is held. Both ends stop by themselves: the plant after its
horizon, the follower on a stop packet or after a silence of ``idle_timeout`` seconds.
"""

from __future__ import annotations

import json
import socket
import struct
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from elsync.errors import InputError
from elsync.scenario import load_scenario
from elsync.sim.run import coordination_loop, prepare

MEAS = struct.Struct("!Id9d")
TAU = struct.Struct("!I3d")
STOP = 0xFFFFFFFF


@dataclass
class LoopStats:
    samples: int = 0
    on_time: int = 0
    late: int = 0
    lost: int = 0
    overruns: int = 0  # periods in which the plant's own work took longer than the period
    wall_s: float = 0.0
    rate_hz: float = 0.0
    max_jitter_ms: float = 0.0
    error_start: float = 0.0
    error_end: float = 0.0
    error_region_last_half: float = 0.0


def _one_follower(sc) -> None:
    if sc.followers and len(sc.followers) > 1:
        raise InputError(f"scenario {sc.name} has {len(sc.followers)} followers; the UDP loop runs one")


def serve_follower(scenario: str, scheme: str, port: int, rate: float, idle_timeout: float = 3.0,
                   host: str = "127.0.0.1") -> dict:  # fmt: skip
    """Answer every measurement packet with τ from :class:`~elsync.deploy.Follower`."""
    from elsync.deploy import Follower

    follower = Follower(scenario, scheme, dt=1.0 / rate)
    _one_follower(follower.scenario)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((host, port))
    sock.settimeout(idle_timeout)
    answered, gaps, last_seq = 0, 0, None
    try:
        while True:
            try:
                data, addr = sock.recvfrom(1024)
            except TimeoutError:
                break
            seq, t, *vals = MEAS.unpack(data)
            if seq == STOP:
                break
            if last_seq is not None and seq <= last_seq:
                continue  # a stale duplicate
            y, x, xdot = np.array(vals[0:3]), np.array(vals[3:6]), np.array(vals[6:9])
            if last_seq is not None:
                for missing in range(last_seq + 1, seq):  # lost measurements: hold the new ones
                    follower.step(missing / rate, y, x, xdot)
                    gaps += 1
            tau = follower.step(seq / rate, y, x, xdot)
            sock.sendto(TAU.pack(seq, *tau), addr)
            answered, last_seq = answered + 1, seq
    finally:
        sock.close()
    return {"answered": answered, "measurement_gaps": gaps}


def run_plant(scenario: str, scheme: str, follower: tuple[str, int], seconds: float, rate: float,
              seed: int = 0, record: Path | None = None) -> LoopStats:  # fmt: skip
    """Simulate leader and follower ships in real time, exchanging packets with the follower."""
    sc = load_scenario(scenario, {"dt": 1.0 / rate, "t_end": seconds})
    _one_follower(sc)
    loop, X0, p, w = prepare(sc, scheme, seed)
    spec = loop.spec
    n_plant = spec.state_index("v").stop
    step, measure = spec.parts.plant_step, spec.parts.plant_measure
    xp = X0[:n_plant].copy()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    period = 1.0 / rate
    steps = loop.steps
    stats = LoopStats()
    tau = np.zeros(3)
    errors = np.empty(steps + 1)
    start = time.perf_counter()
    for k in range(steps + 1):
        tick = start + k * period
        now = time.perf_counter()
        if now < tick:
            time.sleep(tick - now)
        stats.max_jitter_ms = max(stats.max_jitter_ms, (time.perf_counter() - tick) * 1e3)
        t = k * period
        y_m, y_f, xdot, target = (np.asarray(a, dtype=float).reshape(-1) for a in measure(t, xp, w[:, k], p))
        errors[k] = float(np.linalg.norm((xp[6:9] - target)[:2]))
        sock.sendto(MEAS.pack(k, t, *y_m, *y_f, *xdot), follower)
        deadline = tick + 0.8 * period
        got = False
        while not got:
            remaining = deadline - time.perf_counter()
            if remaining <= 0:
                break
            sock.settimeout(remaining)
            try:
                seq, *vals = TAU.unpack(sock.recv(1024))
            except TimeoutError:
                break
            if seq == k:
                tau, got = np.array(vals), True
            elif seq < k:
                stats.late += 1
        stats.on_time += got
        stats.samples += 1
        if k < steps:
            xp = np.asarray(step(t, xp, tau, w[:, k], p), dtype=float).reshape(-1)
        if time.perf_counter() > tick + period:
            stats.overruns += 1
    stats.wall_s = time.perf_counter() - start
    sock.sendto(MEAS.pack(STOP, 0.0, *([0.0] * 9)), follower)
    sock.close()
    stats.lost = stats.samples - stats.on_time - stats.late
    stats.rate_hz = stats.samples / stats.wall_s
    stats.error_start, stats.error_end = float(errors[0]), float(errors[-1])
    stats.error_region_last_half = float(errors[steps // 2 :].max())
    if record is not None:
        record.write_text(json.dumps(asdict(stats), indent=2))
    return stats


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def udp_loop(scenario: str, scheme: str, seconds: float, rate: float, seed: int = 0) -> LoopStats:
    """Start ``elsync serve-follower`` as a process, run the plant here, stop both."""
    port = free_port()
    coordination_loop(load_scenario(scenario, {"dt": 1.0 / rate, "t_end": seconds}), scheme)  # compile first
    cmd = [sys.executable, "-m", "elsync.cli", "serve-follower", scenario, "--scheme", scheme,
           "--port", str(port), "--rate", str(rate)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_until_ready(port, proc)
        return run_plant(scenario, scheme, ("127.0.0.1", port), seconds, rate, seed)
    finally:
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()


def _wait_until_ready(port: int, proc: subprocess.Popen, timeout: float = 30.0) -> None:
    """The follower is ready when its port is taken (binding it here fails)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"serve-follower exited early: {proc.stderr.read() if proc.stderr else ''}")
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                return
        time.sleep(0.05)
    raise RuntimeError("serve-follower did not start in time")
