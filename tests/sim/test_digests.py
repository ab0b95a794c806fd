"""Every packaged scenario × scheme gives the numbers recorded in ``tests/data/digests.json``,
bit for bit (10 s horizons, seed 0, the compiled path): a redesign of the loop's assembly must
not change a single number. ``python -m tests.sim.test_digests`` rewrites the file (only do so
for a change that is meant to change the numbers, and say why in the commit)."""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

import elsync
from elsync.errors import InputError
from elsync.scenario import load_scenario, packaged_scenarios
from elsync.sim.cf import per_dof
from elsync.sim.compile import jit_enabled

DATA = Path(__file__).parents[1] / "data" / "digests.json"
HORIZON = 10.0
SHORT = {"t_end": HORIZON, "steady_window": [HORIZON / 2, HORIZON]}


def cases() -> list[tuple[str, str | None]]:
    """Every packaged scenario with each scheme it has gains for; one of several followers also
    with each follower's own (None)."""
    out = []
    for name in packaged_scenarios():
        sc = load_scenario(name)
        out += [(name, s) for s, cfg in sc.schemes.model_dump().items() if cfg is not None]
        out += [(name, None)] if sc.followers else []
    return out


def digest(name: str, scheme: str | None) -> str:
    """sha256 of every recorded signal and coordinate (name, dims, float64 bytes); a refused run
    is its message."""
    try:
        ds = elsync.run(name, scheme=scheme, seed=0, **SHORT)
    except InputError as exc:
        return f"refused: {exc}"
    h = hashlib.sha256()
    # each signal over its DOFs (the CF dataset's parts of one unit put back together): the layout
    # the digests were first taken of, so that splitting a signal by unit changes no digest
    signals = {v.attrs.get("dof_signal", k) for k, v in ds.data_vars.items()}
    for key in sorted(signals | set(ds.coords) - {"axis", "angle"}):
        var = per_dof(ds, key).variable if key in signals else ds.variables[key]
        h.update(f"{key}{var.dims}".encode())
        values = np.ascontiguousarray(var.values)
        h.update(values.astype(float).tobytes() if values.dtype.kind in "fiu" else str(values.tolist()).encode())
    return h.hexdigest()


def leader_digest(name: str) -> str:
    ds = elsync.run_leader(name, **SHORT)
    signals = sorted({v.attrs.get("dof_signal", k) for k, v in ds.data_vars.items()})
    values = (np.ascontiguousarray(per_dof(ds, k).values).tobytes() for k in signals)
    return hashlib.sha256(b"".join(values)).hexdigest()


@pytest.mark.skipif(not jit_enabled(), reason="the digests are of the compiled path")
def test_every_packaged_run_gives_the_recorded_numbers():
    recorded = json.loads(DATA.read_text())
    now = {f"{name}|{scheme}": digest(name, scheme) for name, scheme in cases()}
    now |= {f"{name}|leader": leader_digest(name) for name in ("paper/nominal", "robot/planar-nominal")}
    assert sorted(now) == sorted(recorded), "a packaged scenario or scheme was added or removed: regenerate"
    changed = [k for k in now if now[k] != recorded[k]]
    assert not changed, f"{len(changed)} runs changed: {changed}"


if __name__ == "__main__":
    out = {f"{n}|{s}": digest(n, s) for n, s in cases()}
    out |= {f"{n}|leader": leader_digest(n) for n in ("paper/nominal", "robot/planar-nominal")}
    DATA.write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")
    print(f"{len(out)} digests written to {DATA}", file=sys.stderr)
