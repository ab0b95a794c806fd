"""The follower over a real UDP socket on loopback, bounded in time. Nothing here depends on the
machine's load: what the timing does is measured in benchmarks/, not asserted."""

import socket
import struct
import threading
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import elsync
from elsync.sim.cf import per_dof
from elsync.udp import MEAS, STOP, TAU, free_port, measurement_packet, serve_follower, udp_loop


def test_udp_loop_answers_every_sample_and_synchronizes():
    stats = udp_loop("paper/nominal", "kinematic", seconds=3.0, rate=100.0)
    assert stats.samples == 301
    assert stats.late + stats.lost + stats.on_time == stats.samples
    assert stats.error_end < 0.25 * stats.error_start  # the follower closes in on the leader
    if stats.on_time == stats.samples:  # nothing late (a quiet machine): exactly the sampled simulation
        ds = elsync.run("paper/nominal", scheme="kinematic", t_end=3.0, **{"follower.sampled": True})
        e = (per_dof(ds, "follower_position") - per_dof(ds, "coordination_target")).isel(time=-1).sel(dof=["x", "y"])
        assert abs(float(np.linalg.norm(e)) - stats.error_end) < 1e-9


def test_a_loop_shorter_than_its_scenario_s_steady_window_runs(tmp_path):
    """The loop measures its own error (over its last half): a scenario's steady window of
    [8, 20] s refused a loop of 1 s ('scenario field steady_window')."""
    (tmp_path / "s.toml").write_text('extends = "paper/nominal"\nt_end = 20.0\nsteady_window = [8.0, 20.0]\n')
    stats = udp_loop(str(tmp_path / "s.toml"), "kinematic", seconds=1.0, rate=50.0)
    assert stats.samples == 51


def test_follower_server_stops_by_itself_when_nobody_talks():
    t0 = time.monotonic()
    result = serve_follower("paper/nominal", "kinematic", free_port(), rate=100.0, idle_timeout=0.5)
    assert result["answered"] == 0 and result["measurement_gaps"] == 0 and not any(result["dropped"].values())
    assert time.monotonic() - t0 < 10


def test_an_arm_is_refused_with_where_to_run_it_instead():
    from elsync.errors import InputError
    from elsync.udp import run_plant

    with pytest.raises(InputError, match="is an arm's; the UDP loop's packets carry a ship's"):
        serve_follower("robot/planar-nominal", "kinematic", free_port(), rate=100.0, idle_timeout=0.1)
    with pytest.raises(InputError, match="elsync.deploy.Follower or the C of elsync codegen"):
        run_plant("robot/puma-nominal", "kinematic", ("127.0.0.1", free_port()), seconds=12.0, rate=100.0)


class _Server:
    """serve_follower in a thread on a free loopback port, and a client socket."""

    def __init__(self) -> None:
        self.port = free_port()
        self.result: dict = {}
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.seq = 0
        self.sock.settimeout(0.5)
        deadline = time.monotonic() + 60  # the server builds its controller first
        while self.valid() is None:
            assert time.monotonic() < deadline and self.thread.is_alive(), "the server did not start"
        self.sock.settimeout(10.0)

    def _serve(self) -> None:
        self.result = serve_follower("paper/nominal", "kinematic", self.port, rate=100.0, idle_timeout=20.0)

    def send(self, data: bytes, sock: socket.socket | None = None) -> None:
        (sock or self.sock).sendto(data, ("127.0.0.1", self.port))

    def valid(self, seq: int | None = None) -> tuple | None:
        self.seq = self.seq + 1 if seq is None else seq
        self.send(measurement_packet(self.seq, self.seq / 100.0, [0.0, 0.0, 0.0, -1.5, 1.0, -0.04, 0.2, 0.0, 0.0]))
        try:
            while True:
                reply = self.sock.recv(1024)
                _, _, seq, *tau = TAU.unpack(reply)
                if seq == self.seq:
                    return tuple(tau)
        except TimeoutError:
            return None

    def stop(self) -> dict:
        self.send(measurement_packet(STOP, 0.0, [0.0] * 9))
        self.thread.join(20)
        self.sock.close()
        return self.result


@pytest.fixture
def server():
    s = _Server()
    yield s
    if s.thread.is_alive():
        s.stop()


def test_the_server_survives_what_the_issue_found(server):
    server.send(b"12345")  # a 5-byte datagram
    assert server.valid() is not None
    far = server.seq + 10_000_000  # a wild jump: resynchronized, not ten million steps
    t0 = time.monotonic()
    assert server.valid(far) is not None and time.monotonic() - t0 < 5
    nan = measurement_packet(server.seq + 1, 0.0, [float("nan")] * 9)
    server.send(nan)
    huge = measurement_packet(server.seq + 2, (server.seq + 2) / 100.0, [1e308] * 9)
    server.send(huge)
    server.seq += 2
    assert server.valid() is not None
    server.send(measurement_packet(server.seq, 0.0, [0.0] * 9))  # a duplicate
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as other:  # a second sender
        server.send(measurement_packet(server.seq + 5, 0.0, [0.0] * 9), other)
    assert server.valid() is not None
    result = server.stop()
    assert result["dropped"]["size"] == 1 and result["dropped"]["non_finite"] == 1
    assert result["dropped"]["rejected"] == 1 and result["dropped"]["stale"] >= 1 and result["dropped"]["sender"] == 1
    assert result["resynchronized"] == 1


FUZZED = {"packets": 0}


def _mutated(data: bytes, flips: list[tuple[int, int]]) -> bytes:
    out = bytearray(data)
    for i, b in flips:
        out[i % len(out)] = b
    return bytes(out)


packets = st.one_of(
    st.binary(max_size=2 * MEAS.size),  # anything
    st.lists(st.tuples(st.integers(0, MEAS.size - 1), st.integers(0, 255)), min_size=1, max_size=8).map(
        lambda flips: _mutated(measurement_packet(7, 0.07, [0.1] * 9), flips)),  # a valid packet, bytes changed
    st.tuples(st.integers(0, 2**32 - 1), st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64),
                                                   min_size=9, max_size=9)).map(
        lambda a: struct.pack("!4sBId9d", b"ELSY", 1, a[0], 0.0, *a[1])),  # well formed, any numbers and sequence
)  # fmt: skip


def _seq(data: bytes) -> int | None:
    """The sequence number of a packet the server would read as one (None: it would not)."""
    if len(data) != MEAS.size:
        return None
    magic, version, seq, *_ = MEAS.unpack(data)
    return seq if (magic, version) == (b"ELSY", 1) else None


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.lists(packets, min_size=1, max_size=5))
def test_fuzz_the_server_still_answers_a_valid_packet(server, data):
    """Random, mutated and well-formed packets of any numbers and sequence (loopback, 150
    examples of up to five packets): after them a valid packet is still answered."""
    seqs = [q for q in map(_seq, data) if q is not None]
    assume(STOP not in seqs and max(seqs, default=0) < STOP - 2)  # the peer's own stop packet stops it
    for d in data:
        server.send(d)
    assert server.valid(max([server.seq, *seqs]) + 1) is not None
    FUZZED["packets"] += len(data)


def test_a_missing_leader_position_is_held_and_a_jump_back_resynchronizes(server):
    """A NaN leader position is a dropout (the last one held, answered), not a dropped packet;
    a packet far behind the last one (a restarted plant) restarts the observer instead of
    being stale forever."""
    server.send(measurement_packet(server.seq + 1, (server.seq + 1) / 100.0,
                                   [float("nan")] * 3 + [-1.5, 1.0, -0.04, 0.2, 0.0, 0.0]))
    server.seq += 1
    reply = server.sock.recv(1024)
    assert TAU.unpack(reply)[2] == server.seq  # answered, with the last leader position held
    server.seq = 2**32 - 2  # one hostile packet far ahead ...
    assert server.valid(server.seq) is not None
    assert server.valid(1) is not None  # ... and the plant, restarted, is served again
    result = server.stop()
    assert result["resynchronized"] == 2 and result["dropped"]["non_finite"] == 0


def test_a_plant_at_another_rate_is_counted_and_a_clock_s_jitter_is_not(server):
    """Packets whose t advances by 1/50 s a sample to a follower at --rate 100: it stepped its
    observer by 0.01 s each without a word; now each is counted (and said at the end). A plant
    stamping Unix time with a millisecond of jitter, three packets lost on the way, is not."""
    state = [0.0, 0.0, 0.0, -1.5, 1.0, -0.04, 0.2, 0.0, 0.0]
    assert server.valid() is not None
    for _ in range(3):
        server.seq += 1
        server.send(measurement_packet(server.seq, server.seq / 50.0, state))
        assert TAU.unpack(server.sock.recv(1024))[2] == server.seq  # (still answered)
    jitter = np.random.default_rng(0).uniform(-1e-3, 1e-3, 12)
    for k, dt in enumerate(jitter):
        server.seq += 4 if k == 6 else 1  # (three lost: stepped through)
        server.send(measurement_packet(server.seq, 1.7e9 + server.seq / 100.0 + dt, state))
        assert TAU.unpack(server.sock.recv(1024))[2] == server.seq
    counted = 3 + 1  # (the three at 50 Hz, and the jump from them to Unix time)
    for _ in range(20):  # a plant at 110 Hz: a step 9 % short, counted once it has drifted past both tolerances
        server.seq += 1
        server.send(measurement_packet(server.seq, 1.7e9 + server.seq / 100.0 + jitter[-1] - (server.seq - 20) / 1100,
                                       state))  # fmt: skip
        assert TAU.unpack(server.sock.recv(1024))[2] == server.seq
    result = server.stop()
    assert result["time_mismatch"] == counted + 5  # (packets 4, 8, 12, 16 and 20 of the 110 Hz run)
    assert result["resynchronized"] == 0 and result["measurement_gaps"] == 3


def test_a_rate_that_does_not_divide_the_scenario_s_horizon_serves():
    """--rate 33.333: the scenario's t_end = 100 s is no whole number of its steps, which the
    follower refused ("t_end ... is not a whole number of steps of dt"), naming no option."""
    done = serve_follower("paper/nominal", "kinematic", free_port(), rate=33.333, idle_timeout=0.2)
    assert done["answered"] == 0 and done["dropped"]["size"] == 0


def test_junk_does_not_keep_the_server_alive():
    port = free_port()
    done = {}
    thread = threading.Thread(target=lambda: done.update(serve_follower("paper/nominal", "kinematic", port,
                                                                        rate=100.0, idle_timeout=1.0)))  # fmt: skip
    thread.start()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        t0 = time.monotonic()
        while thread.is_alive() and time.monotonic() - t0 < 30:
            s.sendto(b"junk", ("127.0.0.1", port))
            time.sleep(0.2)
    thread.join(5)
    assert not thread.is_alive() and done["answered"] == 0 and done["dropped"]["size"] > 0


def test_a_plant_that_no_follower_answers_says_so():
    """Every packet lost (no serve-follower on the port, or one that had timed out): the plant
    reported "0 on time, 101 lost" and exit 0."""
    from typer.testing import CliRunner

    from elsync.cli import app

    res = CliRunner().invoke(app, ["serve-plant", "paper/nominal", "--follower", f"127.0.0.1:{free_port()}",
                                   "--seconds", "0.2", "--rate", "50"])  # fmt: skip
    said = " ".join(res.output.split())
    assert res.exit_code == 1 and "0 on time" in said and "no reply from 127.0.0.1:" in said, said
