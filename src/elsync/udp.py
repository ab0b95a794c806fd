"""The deployable follower under real timing: a plant-simulator process and a controller
process exchanging measurements and forces over UDP at a fixed rate.

Packets (network byte order): plant → follower ``!4sBId9d`` = ``b"ELSY"``, version 1, sequence
number, t, measured leader position, measured follower position, follower velocity; follower →
plant ``!4sBI3d`` = the same header, sequence number and τ. The plant waits for sample k's τ
until 80 % of the period has passed: later it counts as *late* (and is used for the next step
only if nothing newer came), never is *lost*; either way the last τ is held. Both ends stop by
themselves: the plant after its horizon, the follower on a stop packet or after a silence of
``idle_timeout`` seconds.

The follower survives anything a network delivers. A packet is dropped, and counted by reason,
when it has the wrong size or header, comes from another sender than the one it serves, is not
newer than the last one answered (a duplicate, reordered or replayed packet), holds a follower
state or time that is not finite, or that the controller refuses (a state far outside any it can
handle, a leader measurement missing for longer than ``max_dropouts``). A packet whose ``t`` has
drifted from ``1/rate`` a sample, since the packet the count last started from, by more than a
quarter of a step and 1 % of the time between them is counted (``time_mismatch``: a plant at
another ``--rate``, which the follower steps at its own, said at the end: at 110 Hz against 100,
one packet in four; a clock's millisecond of jitter or its drift is not). A missing (NaN) leader
position is a dropout: the last one is held. Missing samples up to ``MAX_CATCH_UP`` are stepped
through with the new measurement held; a larger jump, forward or back (a restarted plant, or a
hostile one), restarts the observer from the new measurement (*resynchronized*). The sender
served is the first valid one, and another one once it has been silent for ``MAX_CATCH_UP``
samples. The server stops on the served sender's stop packet, or when no valid packet has come
for ``idle_timeout`` seconds (junk does not keep it alive).
"""

from __future__ import annotations

import socket
import struct
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from elsync._arrays import is_finite_real
from elsync._files import write_json
from elsync.errors import ElsyncError, InputError
from elsync.scenario import load_scenario
from elsync.sim.run import coordination_loop, prepare

MAGIC, VERSION = b"ELSY", 1
MEAS = struct.Struct("!4sBId9d")
TAU = struct.Struct("!4sBI3d")
STOP = 0xFFFFFFFF
MAX_CATCH_UP = 100  # missing samples stepped through at most (1 s at 100 Hz); more: resynchronize
DROPS = ("size", "header", "sender", "stale", "non_finite", "rejected")


def measurement_packet(seq: int, t: float, values) -> bytes:
    return MEAS.pack(MAGIC, VERSION, seq, t, *values)


def tau_packet(seq: int, tau) -> bytes:
    return TAU.pack(MAGIC, VERSION, seq, *tau)


def _port(port: int, option: str = "--port") -> int:
    if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
        raise InputError(f"{option} must be a port number from 1 to 65535, got {port!r}")
    return port


def _positive(value: float, option: str) -> float:
    if not is_finite_real(value) or value <= 0:
        raise InputError(f"{option} must be a positive number, got {value!r}")
    return float(value)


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


def _loop_scenario(scenario: str, seconds: float, rate: float):
    """The scenario as the loop runs it: ``--rate``'s step over ``--seconds``, its steady window
    the default one (the loop measures its own, over the last half: a scenario's [8, 20] s window
    refused a 1 s loop), one ship follower."""
    sc = load_scenario(scenario, {"dt": 1.0 / rate, "t_end": seconds, "steady_window": None})
    _one_follower(sc)
    return sc


def _one_follower(sc) -> None:
    """What the UDP loop's packets can carry: one ship follower."""
    if sc.followers and len(sc.followers) > 1:
        raise InputError(f"scenario {sc.name} has {len(sc.followers)} followers; the UDP loop runs one")
    if sc.is_arm:
        raise InputError(f"scenario {sc.name} is an arm's; the UDP loop's packets carry a ship's leader position, "
                         "position and velocity (3 + 3 + 3 doubles): run an arm's controller with "
                         "elsync.deploy.Follower or the C of elsync codegen")  # fmt: skip


def serve_follower(scenario: str, scheme: str | None, port: int, rate: float, idle_timeout: float = 3.0,
                   host: str = "127.0.0.1") -> dict:  # fmt: skip
    """Answer every valid measurement packet with τ from :class:`~elsync.deploy.Follower`; drop
    the others, counting why (``dropped``), and keep serving."""
    from elsync.deploy import Follower

    _port(port)
    _positive(rate, "--rate")
    _positive(idle_timeout, "--idle-timeout")
    # (its step the rate's, its horizon whole steps of it: a scenario's t_end refused --rate 33.333)
    steps = max(2, round(load_scenario(scenario).t_end * rate))
    follower = Follower(_loop_scenario(scenario, steps / rate, rate), scheme)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise InputError(f"--port {port}: cannot listen on {host}:{port} ({exc.strerror or exc})") from None
    answered, gaps, resyncs, mismatched, last_seq, peer = 0, 0, 0, 0, None, None
    anchor: tuple[int, float] | None = None  # (seq, t) the rate's drift is measured from
    dropped = dict.fromkeys(DROPS, 0)
    last_valid = time.monotonic()
    try:
        while True:
            remaining = idle_timeout - (time.monotonic() - last_valid)
            if remaining <= 0:
                break
            sock.settimeout(remaining)
            try:
                data, addr = sock.recvfrom(4096)
            except TimeoutError:
                break
            except OSError:  # (an ICMP error from an earlier reply: nothing to do with this packet)
                continue
            if len(data) != MEAS.size:
                dropped["size"] += 1
                continue
            magic, version, seq, t, *vals = MEAS.unpack(data)
            if magic != MAGIC or version != VERSION:
                dropped["header"] += 1
                continue
            if peer is not None and addr != peer:
                if time.monotonic() - last_valid < MAX_CATCH_UP / rate:
                    dropped["sender"] += 1
                    continue
                peer, last_seq, anchor = None, None, None  # the one served is gone: serve this one, from scratch
                follower.reset()
            if seq == STOP:
                if peer is not None:
                    break
                dropped["sender"] += 1  # (a stop from nobody served)
                continue
            if last_seq is not None and last_seq - MAX_CATCH_UP <= seq <= last_seq:
                dropped["stale"] += 1  # a duplicate, reordered or replayed packet
                continue
            values = np.array(vals)
            if not (np.all(np.isfinite(values[3:])) and np.isfinite(t)):
                dropped["non_finite"] += 1
                continue
            y, x, xdot = values[0:3], values[3:6], values[6:9]  # a NaN leader position is a dropout
            near = last_seq is not None and 0 <= seq - last_seq - 1 <= MAX_CATCH_UP
            # its t against the anchor's at --rate: a quarter of a step for a clock's jitter, 1 % of
            # the time between them for its drift; beyond both, a plant at another rate
            if not near:
                anchor = None
            elif anchor is not None:
                steps = (seq - anchor[0]) / rate
                if abs(t - anchor[1] - steps) > 0.25 / rate + 0.01 * steps:
                    mismatched, anchor = mismatched + 1, None  # (counted once, and from here again)
            try:
                if last_seq is not None and not near:
                    follower.reset()  # a jump: start over from this measurement, do not step through it
                    resyncs += 1
                elif last_seq is not None:
                    for missing in range(last_seq + 1, seq):  # lost measurements: hold the new ones
                        follower.step(missing / rate, y, x, xdot)
                        gaps += 1
                tau = follower.step(seq / rate, None if not np.all(np.isfinite(y)) else y, x, xdot)
            except ElsyncError:
                dropped["rejected"] += 1
                follower.reset()  # the catch-up may have moved its state: start over from the next one
                last_seq, anchor = seq, None
                continue
            sock.sendto(tau_packet(seq, tau), addr)
            answered, last_seq, peer, last_valid = answered + 1, seq, addr, time.monotonic()
            anchor = anchor or (seq, t)
    finally:
        sock.close()
    return {"answered": answered, "measurement_gaps": gaps, "resynchronized": resyncs, "time_mismatch": mismatched,
            "dropped": dropped}  # fmt: skip


def run_plant(scenario: str, scheme: str, follower: tuple[str, int], seconds: float, rate: float,
              seed: int = 0, record: Path | None = None) -> LoopStats:  # fmt: skip
    """Simulate leader and follower ships in real time, exchanging packets with the follower."""
    _whole_samples(seconds, rate)
    _port(follower[1], "--follower port")
    try:
        socket.getaddrinfo(follower[0], follower[1], socket.AF_INET, socket.SOCK_DGRAM)
    except socket.gaierror as exc:
        raise InputError(f"--follower: unknown host {follower[0]!r} ({exc.strerror})") from None
    sc = _loop_scenario(scenario, seconds, rate)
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
        sock.sendto(measurement_packet(k, t, [*y_m, *y_f, *xdot]), follower)
        deadline = tick + 0.8 * period
        got = False
        while not got:
            remaining = deadline - time.perf_counter()
            if remaining <= 0:
                break
            sock.settimeout(remaining)
            try:
                reply = sock.recv(1024)
            except TimeoutError:
                break
            if len(reply) != TAU.size:
                continue
            magic, version, seq, *vals = TAU.unpack(reply)
            if magic != MAGIC or version != VERSION:
                continue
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
    sock.sendto(measurement_packet(STOP, 0.0, [0.0] * 9), follower)
    sock.close()
    stats.lost = stats.samples - stats.on_time - stats.late
    stats.rate_hz = stats.samples / stats.wall_s
    stats.error_start, stats.error_end = float(errors[0]), float(errors[-1])
    stats.error_region_last_half = float(errors[steps // 2 :].max())
    if record is not None:
        write_json(record, asdict(stats))
    return stats


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


MAX_SAMPLES = 10**8  # a UDP loop's samples at most (a day at 1 kHz)


def _whole_samples(seconds: float, rate: float) -> None:
    """``--seconds`` a whole number of samples at ``--rate`` (said in the options' own names,
    before the scenario would say it of its t_end and dt)."""
    _positive(rate, "--rate")
    _positive(seconds, "--seconds")
    samples = seconds * rate
    count = InputError(f"--seconds {seconds:g} at --rate {rate:g} Hz is {samples:.3g} samples: --seconds × --rate "
                       f"must be 1 to {MAX_SAMPLES:.0e} (a loop's samples are held in memory)")  # fmt: skip
    if not samples <= MAX_SAMPLES:  # (inf samples stopped round())
        raise count
    if abs(samples - round(samples)) > 1e-9 * max(1.0, samples):
        raise InputError(f"--seconds {seconds:g} is not a whole number of samples at --rate {rate:g} Hz")
    if samples < 0.5:  # (none at all passed as a whole number)
        raise count


def udp_loop(scenario: str, scheme: str, seconds: float, rate: float, seed: int = 0) -> LoopStats:
    """Start ``elsync serve-follower`` as a process, run the plant here, stop both."""
    _whole_samples(seconds, rate)
    port = free_port()
    coordination_loop(_loop_scenario(scenario, seconds, rate), scheme)  # refused or compiled first, not in the child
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
            said = " ".join(part.read().strip() for part in (proc.stdout, proc.stderr) if part)  # (its error: stdout)
            raise RuntimeError(f"serve-follower exited early: {said or f'exit status {proc.returncode}'}")
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                return
        time.sleep(0.05)
    raise RuntimeError("serve-follower did not start in time")
