"""The follower's observer and coordination controller as a discrete-time component for a real
control loop, and as dependency-free C.

:class:`Follower` runs, at the scenario's sample time ``dt``, exactly the controller of the
simulation with ``follower.sampled = true``: the measurements of sample k are held, ``τ_k`` is
computed from them, and the observer's states are advanced by one RK4 step. Both use the same
CasADi function (``follower_step`` of :mod:`elsync.sim.assemble`), so the equations exist once.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from elsync._arrays import is_finite_real, is_whole
from elsync._files import write_text
from elsync.errors import ElsyncError, InputError
from elsync.scenario import Scenario, load_scenario
from elsync.scenario.schema import FollowerView, keyword_overrides
from elsync.sim.parts import Context, controller
from elsync.sim.resolve import controller_structure, controller_values

SINGULAR_CONDITION = 1e12  # J's condition number beyond which an arm's joint state is refused


class MeasurementDropout(ElsyncError, RuntimeError):
    """The leader measurement has been missing for more samples than allowed."""


def _controller(sc: Scenario, view: FollowerView) -> tuple[controller.Controller, ca.Function, ca.Function,
                                                          np.ndarray]:  # fmt: skip
    """A follower's controller built alone (no leader, no disturbances): its step and
    initial-state functions and its parameter values."""
    ctx = Context(ca.SX.sym("t"))
    ctl = controller.build(controller_structure(sc, view), ctx, sc.n)
    p = ctx.P.symbol()
    return ctl, ctl.step_function(p), ctl.initial_function(p), ctx.P.pack(controller_values(sc, view))


class Follower:
    """``step(t, y_leader, x, xdot) -> tau`` at a fixed sample time (for an arm, ``x`` and
    ``xdot`` are its joint angles and rates, ``tau`` its joint torques).

    Parameters
    ----------
    scenario, scheme:
        Where the gains, the control model, the separation, the actuator limits and ``dt`` come
        from (a packaged name, a path or a :class:`~elsync.scenario.Scenario`), and which scheme
        (None: the follower's own in a scenario of several, else ``kinematic``).
    follower:
        Which of a scenario's ``[[followers]]`` (by name; default the first).
    max_dropouts:
        How many consecutive samples the leader measurement may be missing (``None`` or NaN):
        the last one is held and :attr:`dropout` is set; one more and :meth:`step` raises.

    An arm's joint state where ``J``'s condition number reaches :data:`SINGULAR_CONDITION` is
    refused unless the control model damps singularities (``singular_threshold``): its
    operational-space model has lost 12 of its 16 digits there (a Puma at q = 0 gave 5e31 N m).
    """

    def __init__(self, scenario: str | Path | Scenario, scheme: str | None = None, *, follower: str | None = None,
                 max_dropouts: int = 10, **overrides: Any) -> None:  # fmt: skip
        if not is_whole(max_dropouts) or not 0 <= max_dropouts < 2**63:
            raise InputError(f"max_dropouts must be a non-negative integer, got {max_dropouts!r}")
        max_dropouts = int(max_dropouts)
        self.scenario = load_scenario(scenario, keyword_overrides(overrides))
        views = self.scenario.follower_views(scheme)
        names = [v.name for v in views]
        if follower is not None and follower not in names:
            raise InputError(f"follower must be one of {', '.join(names)}, got {follower!r}")
        view = views[names.index(follower) if follower is not None else 0]
        self.scheme, self.follower = view.scheme, view.name
        self.controller, self._step, self._init, self._p = _controller(self.scenario, view)
        self.dt = self.scenario.dt
        self.dof_names = tuple(self.controller.platform.model.signals.dof_names)
        self.n = len(self.dof_names)
        # each input's length: the DOFs', but a pose of position and quaternion has 7 for an arm's 6
        self.sizes = tuple(int(self._step.size1_in(i)) for i in range(3))
        self.max_dropouts = max_dropouts
        # (the leader's pose a position and a unit quaternion: an arm's of quaternion orientation alone)
        self._quaternion = bool(self.controller.platform.model.signals.pose_names)
        plant = self.controller.platform.plant
        self._jacobian = None
        if self.controller.platform.arm and plant.dls.threshold <= 0:
            q = ca.SX.sym("q", plant.n)
            self._jacobian = ca.Function("J", [q], [plant.jacobian(q)])
        self.reset()

    def reset(self) -> None:
        """Forget the observer's state; the next step starts it from its measurements."""
        self._x: np.ndarray | None = None
        self._last_y: np.ndarray | None = None
        self._t: float | None = None
        self.dropouts = 0
        self.dropout = False

    def _vector(self, value: Sequence[float] | np.ndarray, field: str, size: int) -> np.ndarray:
        arr = _numbers(value)
        if arr is None:
            raise InputError(f"{field} must be a vector of {size} numbers, got {value!r}")
        if arr.shape != (size,):
            raise InputError(f"{field} must be a vector of length {size}, got shape {arr.shape}")
        return arr

    def step(self, t: float, y_leader: Sequence[float] | np.ndarray | None, x: Sequence[float] | np.ndarray,
             xdot: Sequence[float] | np.ndarray) -> np.ndarray:  # fmt: skip
        """The follower's actuator force (body frame) for sample time ``t``, from the measured
        leader position, the follower's measured position and its velocity."""
        x, xdot = self._vector(x, "x", self.sizes[1]), self._vector(xdot, "xdot", self.sizes[2])
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(xdot))):
            raise InputError(f"follower state at t = {t} is not finite: x = {x.tolist()}, xdot = {xdot.tolist()}")
        if not is_finite_real(t):
            raise InputError(f"t must be a finite time in seconds, got {t!r}")
        t = float(t)
        # within a thousandth of a step, and the rounding of t itself: relative to t alone, a Unix
        # time (1.7e9 s) let a repeated or halved step through
        if self._t is not None and abs(t - self._t - self.dt) > 1e-3 * self.dt + 4 * np.spacing(abs(float(t))):
            raise InputError(f"step called at t = {t} s, expected t = {self._t + self.dt} s (sample time {self.dt} s)")
        y = None if y_leader is None else self._vector(y_leader, "y_leader", self.sizes[0])
        if self._quaternion and y is not None and np.all(np.isfinite(y)) and not np.linalg.norm(y[3:]) > 1e-6:
            raise InputError(f"y_leader's orientation {y[3:].tolist()} is no rotation: a unit quaternion (norm 1) "
                             "expected after the position")  # fmt: skip
        if self._jacobian is not None and not (cond := np.linalg.cond(self._jacobian(x).full())) < SINGULAR_CONDITION:
            raise InputError(f"at t = {t} s the follower's joints q = {x.tolist()} are at a singularity of its "
                             f"Jacobian (condition number {cond:.3g}): its operational-space model is not defined "
                             "there; set control_model.singular_threshold (damped least squares) to pass "
                             "through singular configurations")  # fmt: skip
        if y is None or not np.all(np.isfinite(y)):
            if self._last_y is None:
                raise MeasurementDropout(f"no leader measurement at t = {t} s and none before it to hold")
            dropouts = self.dropouts + 1
            if dropouts > self.max_dropouts:
                raise MeasurementDropout(f"leader measurement missing for {dropouts} consecutive samples "
                                         f"at t = {t} s (limit {self.max_dropouts})")  # fmt: skip
            y, dropout = self._last_y, True
        else:
            dropouts, dropout = 0, False
        state = self._x if self._x is not None else np.asarray(self._init(y, x, xdot, self._p), dtype=float).ravel()
        tau, x_next = self._step(y, x, xdot, state, self._p)
        tau, x_next = np.asarray(tau, dtype=float).reshape(-1), np.asarray(x_next, dtype=float).reshape(-1)
        if not (np.all(np.isfinite(tau)) and np.all(np.isfinite(x_next))):  # the observer is left as it was
            raise InputError(f"at t = {t} s the controller's force is not finite for y_leader = {y.tolist()}, "
                             f"x = {x.tolist()}, xdot = {xdot.tolist()}: far outside any state it can handle")
        self._x, self._last_y, self._t = x_next, y, t  # (a refused step changes nothing)
        self.dropouts, self.dropout = dropouts, dropout
        return tau

    def state(self) -> dict:
        """Everything :meth:`restore` needs to continue exactly from here."""
        copy = None if self._x is None else self._x.copy()
        last = None if self._last_y is None else self._last_y.copy()
        return {"observer": copy, "last_y": last, "t": self._t, "dropouts": self.dropouts,
                "controller": self._signature()}

    def __reduce__(self):
        # (its CasADi expressions do not pickle: the follower is built again where it is
        # unpickled, from its scenario, and continues from its state)
        return _follower_of, (self.scenario, self.scheme, self.follower, self.max_dropouts, self.state(),
                              self.dropout)  # fmt: skip

    def _signature(self) -> str:
        """Which controller a state belongs to: the scheme, its states and the follower."""
        return f"{self.scheme}:{','.join(s for s, _ in self.controller.states)}:{self.follower}"

    def restore(self, state: dict) -> None:
        """Continue from a :meth:`state` (each field checked: a wrong one is refused, naming it)."""
        keys = ("observer", "last_y", "t", "dropouts", "controller")
        if not isinstance(state, dict) or set(state) != set(keys):
            raise InputError(f"state must be what Follower.state() returns, a dict of {', '.join(keys)}")
        if not isinstance(state["controller"], str) or state["controller"] != self._signature():
            raise InputError(f"state['controller'] is {state['controller']!r}, a state of another controller than "
                             f"this one ({self._signature()})")  # fmt: skip

        def vector(key: str, size: int) -> np.ndarray | None:
            if state[key] is None:
                return None
            arr = _numbers(state[key])
            if arr is None:
                raise InputError(f"state[{key!r}] must be {size} numbers or None, got {state[key]!r}")
            arr = arr.reshape(-1)
            if arr.size != size:
                raise InputError(f"state[{key!r}] must be {size} numbers, got {arr.size}")
            if not np.all(np.isfinite(arr)):
                raise InputError(f"state[{key!r}] must be finite, got {arr.tolist()}")
            return arr

        observer, last = vector("observer", self._step.nnz_in(3)), vector("last_y", self.sizes[0])  # (in 3: the state)
        if (observer is None) != (last is None):  # (state() gives both or neither)
            raise InputError("state['observer'] and state['last_y'] must both be set or both None, as "
                             f"Follower.state() gives them; got observer {'None' if observer is None else 'set'}, "
                             f"last_y {'None' if last is None else 'set'}")  # fmt: skip
        t, dropouts = state["t"], state["dropouts"]
        if t is not None and not is_finite_real(t):
            raise InputError(f"state['t'] must be a finite time or None, got {t!r}")
        if (isinstance(dropouts, bool) or not isinstance(dropouts, numbers.Integral)
                or not 0 <= dropouts <= self.max_dropouts):  # fmt: skip
            raise InputError(f"state['dropouts'] must be an integer from 0 to max_dropouts = {self.max_dropouts}, "
                             f"got {dropouts!r}")
        if last is None and (dropouts or t is not None):  # (a state before the first step has neither)
            raise InputError(f"state['dropouts'] and state['t'] must be 0 and None before a first step (no last_y), "
                             f"got {dropouts!r} and {t!r}")  # fmt: skip
        self._x, self._last_y = observer, last
        self._t, self.dropouts = None if t is None else float(t), int(dropouts)

    def baked_functions(self) -> tuple[ca.Function, ca.Function]:
        """The step and initial-state functions with this follower's numbers as constants
        (what :func:`codegen` writes as C)."""
        names = [self._step.name_in(i) for i in range(3)]  # y_leader, then y_follower, xdot or q, qdot
        ym, yf, xd = (ca.MX.sym(n, size) for n, size in zip(names, self.sizes, strict=True))
        state = ca.MX.sym("state", self._step.nnz_in(3))
        p = ca.DM(self._p)
        tau, nxt = self._step(ym, yf, xd, state, p)
        step = ca.Function("elsync_follower_step", [ym, yf, xd, state], [tau, nxt],
                           [*names, "state"], ["tau", "state_next"])  # fmt: skip
        init = ca.Function("elsync_follower_init", [ym, yf, xd], [self._init(ym, yf, xd, p)],
                           names, ["state"])  # fmt: skip
        return step, init


def _numbers(value: object) -> np.ndarray | None:
    """``value`` as an array of floats, or None where it is not numbers (strings, booleans,
    objects, a ragged list: numpy's "inhomogeneous shape")."""
    try:
        raw = np.asarray(value)
    except ValueError:
        return None
    return raw.astype(float) if raw.dtype.kind in "iuf" else None


def _follower_of(scenario: Scenario, scheme: str, follower: str, max_dropouts: int, state: dict,
                 dropout: bool) -> Follower:  # fmt: skip
    try:
        out = Follower(scenario, scheme, follower=follower, max_dropouts=max_dropouts)
    except InputError:
        raise
    except (ImportError, ValueError) as exc:  # (a plant or scheme of the user's own, not importable here)
        raise InputError(f"a pickled Follower of {scenario.name}: its controller cannot be built in this process "
                         f"({exc}); a plant or scheme of your own must be importable here too") from None
    out.restore(state)
    out.dropout = dropout
    return out


_API_H = """\
/* elsync follower controller: {scenario}, {scheme} scheme, generated by elsync {version}.
 *
 * A sampled-data controller at a fixed sample time of {dt} s: call elsync_follower_initialize
 * once with the first measurements, then elsync_follower_update once per sample.
 * Gains, control model, separation and actuator limits are compiled in as constants.
 *
 * Arguments ({frame}):
 *   y_leader[{ny}]    measured leader {leader}
 *   {a}[{n}]  {a_doc}
 *   {b}[{n}]  {b_doc}
 *   state[{n_state}]      observer state ({state_names}); updated in place
 *   tau[{n}]         output: {tau_doc}, after saturation
 * Both functions return 0 on success, ELSYNC_FOLLOWER_NOT_FINITE (2) when a measurement or
 * the state is not finite (a missing measurement: hold the last one, as elsync.deploy.Follower
 * does; main.c shows how) and ELSYNC_FOLLOWER_DIVERGED (3) when the result is not (a state far
 * outside any the controller can handle); on either, state and tau are left as they were.{arm_note}
 */
#ifndef ELSYNC_FOLLOWER_API_H
#define ELSYNC_FOLLOWER_API_H
#define ELSYNC_FOLLOWER_N {n}
#define ELSYNC_FOLLOWER_NY {ny}
#define ELSYNC_FOLLOWER_NSTATE {n_state}
#define ELSYNC_FOLLOWER_DT {dt!r}
#define ELSYNC_FOLLOWER_NOT_FINITE 2
#define ELSYNC_FOLLOWER_DIVERGED 3
int elsync_follower_initialize(const double y_leader[{ny}], const double {a}[{n}], const double {b}[{n}],
                               double state[ELSYNC_FOLLOWER_NSTATE]);
int elsync_follower_update(const double y_leader[{ny}], const double {a}[{n}], const double {b}[{n}],
                           double state[ELSYNC_FOLLOWER_NSTATE], double tau[{n}]);
#endif
"""

_API_C = """\
/* Thin wrappers over the CasADi-generated functions: static work memory, no allocation.
 * Inputs and results are checked (one NaN would stay in the observer's state for good). */
#include <math.h>
#include "elsync_follower.h"
#include "elsync_follower_api.h"

static casadi_int iw[{sz_iw}];
static casadi_real w[{sz_w}];

static int all_finite(const double v[], int count) {{
  for (int i = 0; i < count; ++i)
    if (!isfinite(v[i])) return 0;
  return 1;
}}

int elsync_follower_initialize(const double y_leader[{ny}], const double {a}[{n}], const double {b}[{n}],
                               double state[ELSYNC_FOLLOWER_NSTATE]) {{
  double first[ELSYNC_FOLLOWER_NSTATE];
  const casadi_real* arg[{sz_arg}] = {{y_leader, {a}, {b}}};
  casadi_real* res[{sz_res}] = {{first}};
  if (!all_finite(y_leader, {ny}) || !all_finite({a}, {n}) || !all_finite({b}, {n})) return ELSYNC_FOLLOWER_NOT_FINITE;
  int flag = elsync_follower_init(arg, res, iw, w, 0);
  if (flag) return flag;
  if (!all_finite(first, ELSYNC_FOLLOWER_NSTATE)) return ELSYNC_FOLLOWER_DIVERGED;
  for (int i = 0; i < ELSYNC_FOLLOWER_NSTATE; ++i) state[i] = first[i];
  return 0;
}}

int elsync_follower_update(const double y_leader[{ny}], const double {a}[{n}], const double {b}[{n}],
                           double state[ELSYNC_FOLLOWER_NSTATE], double tau[{n}]) {{
  double next[ELSYNC_FOLLOWER_NSTATE], out[{n}];
  const casadi_real* arg[{sz_arg}] = {{y_leader, {a}, {b}, state}};
  casadi_real* res[{sz_res}] = {{out, next}};
  if (!all_finite(y_leader, {ny}) || !all_finite({a}, {n}) || !all_finite({b}, {n})
      || !all_finite(state, ELSYNC_FOLLOWER_NSTATE)) return ELSYNC_FOLLOWER_NOT_FINITE;
  int flag = elsync_follower_step(arg, res, iw, w, 0);
  if (flag) return flag;
  if (!all_finite(out, {n}) || !all_finite(next, ELSYNC_FOLLOWER_NSTATE)) return ELSYNC_FOLLOWER_DIVERGED;
  for (int i = 0; i < ELSYNC_FOLLOWER_NSTATE; ++i) state[i] = next[i];
  for (int i = 0; i < {n}; ++i) tau[i] = out[i];
  return 0;
}}
"""

_MAIN_C = """\
/* Example: reads one sample a line from standard input,
 *   t y_leader[{ny}] {a}[{n}] {b}[{n}]
 * and prints t and tau[{n}] for each. t must advance by the sample time ELSYNC_FOLLOWER_DT a
 * line; a missing leader measurement (nan) holds the last one, for at most MAX_DROPOUTS samples
 * in a row (the Follower's max_dropouts). A malformed line or a failed update is said on
 * standard error, exit 2. Build with `make`, run `./follower < samples.txt`. */
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include "elsync_follower_api.h"

#define N ELSYNC_FOLLOWER_N
#define NY ELSYNC_FOLLOWER_NY
#define COUNT (1 + NY + 2 * N)
#define MAX_DROPOUTS {max_dropouts}LL

/* One line of standard input into buf, without its newline: its length; -1 at the end of the
 * input, -2 for a line longer than the buffer, -3 for one holding a NUL byte (not text). */
static long read_line(char *buf, long size) {{
  long n = 0, kept = 0;
  int c, nul = 0, any = 0;
  while ((c = getchar()) != EOF) {{
    any = 1;
    if (c == '\\n') break;
    if (c == '\\0') nul = 1;
    else if (kept < size - 1) buf[kept++] = (char)c;
    ++n;
  }}
  buf[kept] = '\\0';
  if (!any) return -1;
  return nul ? -3 : n > size - 1 ? -2 : n;
}}

int main(void) {{
  double v[COUNT], last[NY], tau[N], state[ELSYNC_FOLLOWER_NSTATE], last_t = 0.0;
  char line[4096];
  int first = 1;
  long long dropouts = 0;
  long len;
  for (long k = 1; (len = read_line(line, sizeof line)) != -1; ++k) {{
    char *p = line, *end;
    int count = 0;
    if (len < 0) {{
      if (len == -3)
        fprintf(stderr, "line %ld: not text (a NUL byte in it)\\n", k);
      else
        fprintf(stderr, "line %ld: longer than %d characters\\n", k, (int)sizeof line - 1);
      return 2;
    }}
    for (double x = strtod(p, &end); end != p; x = strtod(p, &end)) {{
      if (count < COUNT) v[count] = x;
      ++count;
      p = end;
    }}
    while (*p == ' ' || *p == '\\t' || *p == '\\r') ++p; /* (read_line took the newline off) */
    if (count == 0 && *p == '\\0') continue; /* a blank line */
    if (count != COUNT || *p != '\\0') {{
      fprintf(stderr, "line %ld: expected %d numbers (t, y_leader[%d], {a}[%d], {b}[%d]), got %d%s\\n", k, COUNT,
              NY, N, N, count, *p ? " and text" : "");
      return 2;
    }}
    /* t: a finite time, a sample time after the last one (as Follower.step asks) */
    if (!isfinite(v[0]) || (!first && fabs(v[0] - last_t - ELSYNC_FOLLOWER_DT) >
                            1e-3 * ELSYNC_FOLLOWER_DT + 4 * DBL_EPSILON * fabs(v[0]))) {{
      if (first)
        fprintf(stderr, "line %ld: t = %.17g, expected a finite time\\n", k, v[0]);
      else
        fprintf(stderr, "line %ld: t = %.17g, expected t = %.17g (sample time %.17g s)\\n", k, v[0],
                last_t + ELSYNC_FOLLOWER_DT, ELSYNC_FOLLOWER_DT);
      return 2;
    }}
    double *yl = v + 1;
    int missing = 0;
    for (int i = 0; i < NY; ++i) missing |= !isfinite(yl[i]);
    if (missing) {{
      if (first || ++dropouts > MAX_DROPOUTS) {{
        if (first)
          fprintf(stderr, "line %ld: the leader measurement is missing and none before it to hold\\n", k);
        else
          fprintf(stderr, "line %ld: the leader measurement is missing for more than %lld samples\\n", k, MAX_DROPOUTS);
        return 2;
      }}
      yl = last;
    }} else {{
      dropouts = 0;
      for (int i = 0; i < NY; ++i) last[i] = yl[i];
    }}
    int flag = first ? elsync_follower_initialize(yl, v + 1 + NY, v + 1 + NY + N, state) : 0;
    if (!flag) flag = elsync_follower_update(yl, v + 1 + NY, v + 1 + NY + N, state, tau);
    if (flag) {{
      fprintf(stderr, "line %ld (t = %.17g): %s\\n", k, v[0],
              flag == ELSYNC_FOLLOWER_NOT_FINITE ? "the follower's measurements are not finite"
              : flag == ELSYNC_FOLLOWER_DIVERGED ? "the controller's force is not finite (far outside any state)"
              : "the controller failed");
      return 2;
    }}
    first = 0;
    last_t = v[0];
    printf("%.17g", v[0]);
    for (int i = 0; i < N; ++i) printf(" %.17g", tau[i]);
    printf("\\n");
  }}
  return 0;
}}
"""

_MAKEFILE = """\
CC ?= cc
CFLAGS ?= -O2 -Wall -Werror
follower: main.c elsync_follower_api.c elsync_follower.c
\t$(CC) $(CFLAGS) -o $@ main.c elsync_follower_api.c elsync_follower.c -lm
clean:
\trm -f follower
"""


def codegen(follower: Follower, out: str | Path) -> list[Path]:
    """Write dependency-free C for ``follower``: the CasADi-generated functions
    (``elsync_follower.c/.h``), a documented API (``elsync_follower_api.h/.c``), an example
    ``main.c`` and a ``Makefile``. Returns the files written."""
    from elsync._version import __version__

    if not isinstance(follower, Follower):
        raise InputError(f"codegen: writes a Follower's C (elsync.Follower(scenario, scheme)), got {follower!r}")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"codegen: {out} is a file, not a folder")
    out.mkdir(parents=True, exist_ok=True)
    step, init = follower.baked_functions()
    cg = ca.CodeGenerator("elsync_follower.c", {"with_header": True})
    cg.add(step)
    cg.add(init)
    cg.generate(str(out) + "/")
    sizes = {"sz_arg": max(step.sz_arg(), init.sz_arg()), "sz_res": max(step.sz_res(), init.sz_res()),
             "sz_iw": max(1, step.sz_iw(), init.sz_iw()), "sz_w": max(1, step.sz_w(), init.sz_w())}  # fmt: skip
    state_names = ", ".join(f"{s}[{size}]" for s, size in follower.controller.states)
    a, b = step.name_in(1), step.name_in(2)  # the follower's own measurements
    if follower.scenario.is_arm:
        pose = follower.controller.platform.model.signals.pose[0]
        words = {"frame": "operational coordinates " + ", ".join(follower.dof_names) + "; joints in rad",
                 "leader": f"pose [{', '.join(pose)}] (the only information about the leader)",
                 "a_doc": "    follower joint angles [rad]", "b_doc": " follower joint rates [rad/s]",
                 "tau_doc": "joint torques [N m]"}  # fmt: skip
    else:
        words = {"frame": "earth frame x = [north, east, heading] in m, m, rad; forces in the body frame",
                 "leader": "position (the only information about the leader)",
                 "a_doc": "measured follower position",
                 "b_doc": "      follower velocity, earth frame [m/s, m/s, rad/s]",
                 "tau_doc": "actuator force, body frame [N, N, N m]"}  # fmt: skip
    names = {"n": follower.n, "ny": follower.sizes[0], "a": a, "b": b}
    files = {
        # (the name in a C comment: a "*/" in it ended the comment and broke the header)
        "elsync_follower_api.h": _API_H.format(scenario=follower.scenario.name.replace("*/", "* /"), arm_note=(
            "\n * An arm's singular joint states are not refused here, as Follower refuses them (J's condition\n"
            " * number 1e12 or more): give its control model a singular_threshold (damped least squares)."
            if follower._jacobian is not None else ""),
                                               scheme=follower.scheme,
                                               version=__version__, dt=follower.dt, n_state=step.nnz_in(3),
                                               state_names=state_names, **names, **words),  # fmt: skip
        "elsync_follower_api.c": _API_C.format(**sizes, **names),
        "main.c": _MAIN_C.format(**names, max_dropouts=follower.max_dropouts),
        "Makefile": _MAKEFILE,
    }
    for name, text in files.items():
        write_text(out / name, text)
    return [out / n for n in ("elsync_follower.c", "elsync_follower.h", *files)]
