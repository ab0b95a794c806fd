"""SIMD lanes: runs of one structure stepped together, one run in each lane of a vector register.

A compiled loop's step is a CasADi SX function: a straight list of scalar instructions. Here
that list is written again in C over GCC vector types (``vector_size``: ``L`` doubles, the lane
width), each instruction acting on ``L`` runs at once, and a driver steps ``L`` runs of the same
structure (different seeds, gains, initial states: anything that is a parameter or a per-step
input) over the horizon. Every instruction is the operation CasADi's own generated code does, in
the same order: additions, multiplications, divisions, negation, ``fabs``, comparisons and
selections lane-wise in the vector unit (IEEE-exact; neither code contracts ``a*b+c`` into one
rounding, :data:`~elsync.sim.compile.COMMON_FLAGS`), the library calls (``sin``, ``cos``, ``atan2``,
``fmin``, …) once per lane through the same libm, a sine and cosine of one value as one
``sincos``. A run in a lane is therefore its scalar run bit for bit (tested on every shipped
loop the lanes take, and on every operation against CasADi's compiled code), but for what C
leaves to the compiler: which zero ``fmin``/``fmax`` return given +0 and −0, a NaN's sign, and a
library call on a value gcc proves constant in the scalar code (``expm1`` of ``c || x``), which
it folds with its own correctly rounded arithmetic where the lanes call libm; no shipped loop
has those. glibc's vector math library would make the calls cheaper, but its results differ
from libm's in the last bits, and a sweep's run would then no longer be the run ``elsync run``
gives for the same seed.

What the lanes do not take, runs one at a time: a step that is not an SX function (an arm's
large step, whose RK4 stages call its right-hand side: the Puma's) or has an operation this
module does not translate (:class:`NotLaneable`).

A lane whose state becomes non-finite is recorded to that step, as a scalar run is, and stops
being written; the others go on (lanes never mix). A batch shorter than ``L`` fills the spare
lanes with copies of its first run, whose results are dropped.
"""

from __future__ import annotations

import ctypes
import functools
import os
from pathlib import Path

import casadi as ca
import numpy as np

from elsync._arrays import is_whole
from elsync.errors import InputError
from elsync.sim.compile import COMMON_FLAGS, build_library

# the C of each operation as CasADi's generated code writes it, on vectors ({0}, {1}: operands)
_VECTOR = {
    ca.OP_ASSIGN: "{0}",
    ca.OP_ADD: "({0}+{1})",
    ca.OP_SUB: "({0}-{1})",
    ca.OP_MUL: "({0}*{1})",
    ca.OP_DIV: "({0}/{1})",
    ca.OP_NEG: "(-{0})",
    ca.OP_TWICE: "(2.*{0})",
    ca.OP_SQ: "({0}*{0})",
    ca.OP_INV: "(1./{0})",
    ca.OP_FABS: "elsync_fabs({0})",
    ca.OP_LT: "elsync_bool({0}<{1})",
    ca.OP_LE: "elsync_bool({0}<={1})",
    ca.OP_EQ: "elsync_bool({0}=={1})",
    ca.OP_NE: "elsync_bool({0}!={1})",
    ca.OP_NOT: "elsync_bool({0}==0.)",
    ca.OP_AND: "elsync_bool(({0}!=0.)&({1}!=0.))",
    ca.OP_OR: "elsync_bool(({0}!=0.)|({1}!=0.))",
    ca.OP_IF_ELSE_ZERO: "elsync_select({0}!=0.,{1})",
}
# library calls, made once per lane: the scalar function CasADi's code calls
_CALLS = {
    ca.OP_SQRT: "sqrt", ca.OP_SIN: "sin", ca.OP_COS: "cos", ca.OP_TAN: "tan", ca.OP_ASIN: "asin",
    ca.OP_ACOS: "acos", ca.OP_ATAN: "atan", ca.OP_EXP: "exp", ca.OP_LOG: "log", ca.OP_SINH: "sinh",
    ca.OP_COSH: "cosh", ca.OP_TANH: "tanh", ca.OP_ASINH: "asinh", ca.OP_ACOSH: "acosh",
    ca.OP_ATANH: "atanh", ca.OP_ERF: "erf", ca.OP_FLOOR: "floor", ca.OP_CEIL: "ceil",
    ca.OP_SIGN: "elsync_sign", ca.OP_LOG1P: "log1p", ca.OP_EXPM1: "expm1",
}  # fmt: skip
_CALLS2 = {ca.OP_POW: "pow", ca.OP_CONSTPOW: "pow", ca.OP_ATAN2: "atan2", ca.OP_FMIN: "fmin",
           ca.OP_FMAX: "fmax", ca.OP_FMOD: "fmod", ca.OP_COPYSIGN: "copysign", ca.OP_HYPOT: "hypot"}  # fmt: skip


class NotLaneable(Exception):
    """A step that cannot be written over lanes (not an SX function, or an operation this module
    does not translate): its runs go one at a time."""


def isa() -> tuple[int, tuple[str, ...]]:
    """``(lane width, compiler flags)`` for this CPU: 8 doubles with AVX-512F, 4 with AVX2, 2 with
    SSE2 (every x86-64; other CPUs: 2, the compiler's own vectors). The flags enter the library's
    hash, so a cache shared by machines of different CPUs keeps one library for each."""
    flags = ""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("flags"):
                    flags = line
                    break
    except OSError:
        pass
    have = set(flags.split())
    if "avx512f" in have:
        return 8, ("-mavx512f", "-mavx2")
    if "avx2" in have:
        return 4, ("-mavx2",)
    return 2, ()


def default_lanes() -> int:
    """The lane width used by default: ``ELSYNC_LANES`` if set, else this CPU's (:func:`isa`)."""
    text = os.environ.get("ELSYNC_LANES", "").strip()
    return check_lanes(int(text) if text.isdigit() else text, "ELSYNC_LANES") if text else isa()[0]


def lane_width(lanes: int | None) -> int:
    """The width asked for (checked by :func:`check_lanes`), or :func:`default_lanes` for None."""
    return default_lanes() if lanes is None else check_lanes(lanes)


def check_lanes(lanes: object, field: str = "lanes") -> int:
    """``lanes`` as a width: a power of two from 1 to 16 (1: the scalar path; wider vectors than
    the CPU's are split by the compiler, and 64 lanes of the planar arm took 40 s to compile)."""
    if not is_whole(lanes) or not 1 <= lanes <= 16 or lanes & (lanes - 1):
        raise InputError(f"{field} must be a power of two from 1 to 16 (1: one run at a time), got {lanes!r}")
    return int(lanes)


def lane_step_source(step: ca.Function, lanes: int) -> str:
    """``static void NAME_lanes(const elsync_v** arg, elsync_v** res)``: ``step`` (an SX
    function) on ``lanes`` runs at once, each argument and result an array of vectors."""
    if not step.is_a("SXFunction"):
        raise NotLaneable(f"{step.name()} is a {step.class_name()}, not an SX function")
    n_w = step.sz_w()
    lines = [f"static void {step.name()}_lanes(const elsync_v** arg, elsync_v** res) {{"]
    pairs = _sincos_pairs(step)
    registers = [f"a{i}" for i in range(n_w)] + [f"c{j}" for j in range(len(pairs))]
    if registers:
        lines.append("  elsync_v " + ", ".join(registers) + ";")
    later: dict[int, str] = {}  # instruction -> the register its value was computed into, with its pair's
    for k in range(step.n_instructions()):
        op = step.instruction_id(k)
        out, args = step.instruction_output(k), [f"a{i}" for i in step.instruction_input(k)]
        if k in later:
            lines.append(f"  a{out[0]}={later[k]};")
        elif k in pairs:
            j, c = pairs[k], f"c{len(later)}"
            later[j] = c
            sin, cos = (f"a{out[0]}", c) if op == ca.OP_SIN else (c, f"a{out[0]}")
            lines.append(f"  ELSYNC_SINCOS({sin}, {cos}, {args[0]});")
        elif op == ca.OP_INPUT:
            i, nz = step.instruction_input(k)
            lines.append(f"  a{out[0]}=arg[{i}][{nz}];")
        elif op == ca.OP_OUTPUT:
            i, nz = out
            lines.append(f"  res[{i}][{nz}]={args[0]};")
        elif op == ca.OP_CONST:
            value = step.instruction_constant(k)
            c = repr(float(value)) if np.isfinite(value) else ("NAN" if np.isnan(value) else
                                                               ("INFINITY" if value > 0 else "-INFINITY"))  # fmt: skip
            lines.append(f"  a{out[0]}=({c})-elsync_zero;")  # (c − (+0) is c, −0 included)
        elif op in _VECTOR:
            lines.append(f"  a{out[0]}={_VECTOR[op].format(*args)};")
        elif op in _CALLS:
            lines.append(f"  ELSYNC_LANEWISE1(a{out[0]}, {_CALLS[op]}, {args[0]});")
        elif op in _CALLS2:
            lines.append(f"  ELSYNC_LANEWISE2(a{out[0]}, {_CALLS2[op]}, {args[0]}, {args[1]});")
        else:
            name = next((n for n in dir(ca) if n.startswith("OP_") and getattr(ca, n) == op), str(op))
            raise NotLaneable(f"{step.name()}: operation {name} is not written over lanes")
    lines.append("}")
    return "\n".join(lines)


def _sincos_pairs(step: ca.Function) -> dict[int, int]:
    """``{k: j}``: instruction k is a sine (cosine) and j > k the cosine (sine) of the same
    value, unchanged in between. Both are then one ``sincos`` call a lane: half the calls, and
    glibc's ``sincos`` gives ``sin`` and ``cos`` bit for bit (checked on 2·10⁷ arguments, tiny to
    10³⁰⁰; the lanes' test compares every run with the scalar one)."""
    pairs: dict[int, int] = {}
    taken: set[int] = set()
    n = step.n_instructions()
    ops = [step.instruction_id(k) for k in range(n)]
    for k in range(n):
        if ops[k] not in (ca.OP_SIN, ca.OP_COS) or k in taken:
            continue
        (a,) = step.instruction_input(k)
        if step.instruction_output(k)[0] == a:  # computed in place: the argument is gone after k
            continue
        other = ca.OP_COS if ops[k] == ca.OP_SIN else ca.OP_SIN
        for j in range(k + 1, n):
            if ops[j] == other and j not in taken and step.instruction_input(j) == [a]:
                pairs[k] = j
                taken.add(j)
                break
            if ops[j] != ca.OP_OUTPUT and step.instruction_output(j)[0] == a:  # the argument overwritten
                break
    return pairs


def _prelude(lanes: int) -> str:
    return f"""#define _GNU_SOURCE
#include <math.h>
#define ELSYNC_L {lanes}
typedef double elsync_v __attribute__((vector_size({8 * lanes})));
static const elsync_v elsync_zero = {{0}};
typedef long long elsync_m __attribute__((vector_size({8 * lanes}))); /* a comparison's lanes: all bits or none */
/* 1.0 where the mask is set (all bits), 0.0 elsewhere: C's 0/1 of a comparison */
static inline elsync_v elsync_bool(elsync_m m) {{ return (elsync_v)(m & (elsync_m)(elsync_zero + 1.0)); }}
/* c ? x : 0, lane by lane (the bits of x where c is set, +0.0 elsewhere) */
static inline elsync_v elsync_select(elsync_m c, elsync_v x) {{ return (elsync_v)(c & (elsync_m)x); }}
/* fabs: the sign bit cleared, as the scalar instruction does */
static inline elsync_v elsync_fabs(elsync_v x) {{
  return (elsync_v)((elsync_m)x & ((elsync_m){{0}} + 0x7fffffffffffffffLL));
}}
static inline double elsync_sign(double x) {{ return x<0 ? -1 : x>0 ? 1 : x; }}
#define ELSYNC_LANEWISE1(r, f, a) do {{ for (int l_ = 0; l_ < ELSYNC_L; ++l_) r[l_] = f(a[l_]); }} while (0)
#ifdef __GLIBC__
#define ELSYNC_SINCOS(s, c, a) do {{ for (int l_ = 0; l_ < ELSYNC_L; ++l_) {{ \\
    double s_, c_; sincos(a[l_], &s_, &c_); s[l_] = s_; c[l_] = c_; }} }} while (0)
#else
#define ELSYNC_SINCOS(s, c, a) do {{ ELSYNC_LANEWISE1(s, sin, a); ELSYNC_LANEWISE1(c, cos, a); }} while (0)
#endif
#define ELSYNC_LANEWISE2(r, f, a, b) do {{ for (int l_ = 0; l_ < ELSYNC_L; ++l_) r[l_] = f(a[l_], b[l_]); }} while (0)
"""


def lane_driver_source(step: ca.Function) -> str:
    """C for the horizon over lanes (:func:`elsync.sim.loop.driver_source` for ``L`` runs):
    ``NAME_run_lanes(m, x0, t, W, p, n, Y, S, done)`` steps the ``m ≤ L`` runs whose buffers the
    pointer arrays ``x0``, ``W``, ``p``, ``Y`` and ``S`` hold (``S``: the second per-step input of
    a five-input step, else ignored), ``n`` steps, writing each run's signals into its ``Y``
    signal after signal (``Y[i * n + k]``: a signal's samples contiguous, as the metrics read
    them) and its number of steps done into ``done`` (a run stops after its first non-finite state
    is recorded, as the scalar driver does)."""
    name = step.name()
    n_x, n_w, n_p, n_y = step.nnz_in(0), step.nnz_in(2), step.nnz_in(3), step.nnz_out(1)
    n_s = step.nnz_in(4) if step.n_in() == 5 else 0

    def arr(n: int) -> int:
        return max(n, 1)

    return f"""
CASADI_SYMBOL_EXPORT void {name}_run_lanes(long long m, const double* const* x0, const double* t,
    const double* const* W, const double* const* p, long long n, double* const* Y, const double* const* S,
    long long* done) {{
  elsync_v xa[{arr(n_x)}], xb[{arr(n_x)}], tv[1], wv[{arr(n_w)}], pv[{arr(n_p)}], sv[{arr(n_s)}], yv[{arr(n_y)}];
  elsync_v *x = xa, *xn = xb, *swap;
  const elsync_v* arg[5] = {{0, tv, wv, pv, sv}};
  elsync_v* res[2] = {{0, yv}};
  int active[ELSYNC_L], src[ELSYNC_L];
  long long k, i, alive = m;
  int l;
  for (l = 0; l < ELSYNC_L; ++l) {{ src[l] = l < m ? l : 0; active[l] = l < m; }}
  for (l = 0; l < ELSYNC_L; ++l) {{
    for (i = 0; i < {n_x}; ++i) x[i][l] = x0[src[l]][i];
    for (i = 0; i < {n_p}; ++i) pv[i][l] = p[src[l]][i];
  }}
  for (k = 0; k < n && alive; ++k) {{
    tv[0] = t[k] - elsync_zero;
    for (l = 0; l < ELSYNC_L; ++l) {{
      const double* wk = W[src[l]] + k * {n_w};
      for (i = 0; i < {n_w}; ++i) wv[i][l] = wk[i];
      {f"const double* sk = S[src[l]] + k * {n_s}; for (i = 0; i < {n_s}; ++i) sv[i][l] = sk[i];" if n_s else ""}
    }}
    arg[0] = x; res[0] = xn;
    {name}_lanes(arg, res);
    for (l = 0; l < m; ++l) {{
      int bad = 0;
      double* yk;
      if (!active[l]) continue;
      yk = Y[l] + k;
      for (i = 0; i < {n_y}; ++i) yk[i * n] = yv[i][l];
      for (i = 0; i < {n_x}; ++i) bad |= !isfinite(x[i][l]);
      if (bad) {{ active[l] = 0; done[l] = k + 1; --alive; }}
    }}
    swap = x; x = xn; xn = swap;
  }}
  for (l = 0; l < m; ++l) if (active[l]) done[l] = k;
}}
"""


LANE_FLAGS = ("-O2", *COMMON_FLAGS)  # no contraction of a*b+c into one rounding, as the scalar code


class LaneDriver:
    """``L`` runs of one step function over the horizon in one native call
    (:func:`lane_driver_source`), on numpy buffers through ctypes."""

    def __init__(self, lib: Path, name: str, lanes: int) -> None:
        self._lib = ctypes.CDLL(str(lib))
        self.fun = getattr(self._lib, f"{name}_run_lanes")
        self.fun.restype = None
        self.fun.argtypes = [ctypes.c_longlong, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p,
                             ctypes.c_longlong, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]  # fmt: skip
        self.lanes = lanes

    def __call__(self, x0: list[np.ndarray], t: np.ndarray, w: list[np.ndarray], p: list[np.ndarray],
                 y: list[np.ndarray], s: list[np.ndarray] | None = None) -> np.ndarray:  # fmt: skip
        """Steps done by each run (at most ``lanes`` runs; every buffer contiguous float64)."""
        m = len(x0)
        if not 1 <= m <= self.lanes:
            raise ValueError(f"{m} runs for {self.lanes} lanes")

        def ptrs(arrays: list[np.ndarray] | None) -> ctypes.Array | None:
            return None if arrays is None else (ctypes.c_void_p * m)(*(a.ctypes.data for a in arrays))

        done = np.zeros(m, dtype=np.int64)
        self.fun(m, ptrs(x0), t.ctypes.data, ptrs(w), ptrs(p), t.size, ptrs(y), ptrs(s), done.ctypes.data)
        return done


@functools.lru_cache(maxsize=1)
def lane_flags() -> tuple[str, ...]:
    """The compiler's flags for the lanes on this CPU."""
    return (*LANE_FLAGS, *isa()[1])


def lane_library(steps: list[ca.Function], lanes: int) -> Path | None:
    """One shared library with every step of ``steps`` over ``lanes`` lanes and its driver;
    raises :class:`NotLaneable` where a step cannot be written so."""
    body = [lane_step_source(step, lanes) + lane_driver_source(step) for step in steps]
    source = _prelude(lanes) + "\n".join(body) + "\n"
    source = "#define CASADI_SYMBOL_EXPORT __attribute__ ((visibility (\"default\")))\n" + source
    return build_library(f"{steps[0].name()}_lanes{lanes}", source, lane_flags(),
                         instead="SIMD lanes unavailable, the runs go one at a time")
