"""`make mutate`: mutation testing of the modules that hold equations, written to
benchmarks/mutation.md.

mutmut (configured in pyproject.toml, ``[tool.mutmut]``) mutates the modules and runs, for each
mutant, the tests marked ``mutation`` that call the mutated function, oracle tests left out
(pass 1). The survivors are then run against the oracle tests, marked ``oracle`` (the numpy
loop, Pinocchio; pass 2). Survivors that no test can kill because they change nothing are listed
in benchmarks/mutation_equivalent.toml, each with its reason and the mutated line, and are
not counted. Runs in CasADi's virtual machine (``ELSYNC_JIT=0``): every mutant builds its
loops anew, so compiling would cost more than simulating.

    .venv/bin/python benchmarks/mutation.py [--resume]   (--resume keeps mutmut's earlier results)
"""

from __future__ import annotations

import argparse
import ast
import difflib
import json
import os
import re
import shutil
import subprocess
import sys
import time
import tomllib
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MUTMUT = [sys.executable, "-m", "mutmut"]
KILLED = {1, 3, -11, -9, 24, -24, 36, 152, 255}  # failed, internal error, crashed, timed out
STATUS = {0: "survived", 33: "no tests", 34: "skipped", 35: "suspicious", None: "not checked"}
VERDICT = {1: "killed", 3: "killed", 36: "timeout", 24: "timeout", -24: "timeout", 152: "timeout", 255: "timeout",
           -11: "crashed", -9: "crashed"}  # fmt: skip


def _env() -> dict[str, str]:
    return {**os.environ, "ELSYNC_JIT": "0", "PYTHONHASHSEED": "0"}


def _results() -> dict[str, int | None]:
    codes: dict[str, int | None] = {}
    for meta in sorted((ROOT / "mutants").rglob("*.py.meta")):
        codes.update(json.loads(meta.read_text())["exit_code_by_key"])
    return codes


def _functions(path: Path) -> dict[str, list[str]]:
    """Every function's source lines in a file, by name."""
    lines = path.read_text().splitlines()
    return {n.name: lines[n.lineno - 1 : n.end_lineno] for n in ast.walk(ast.parse("\n".join(lines)))
            if isinstance(n, ast.FunctionDef)}  # fmt: skip


def _diffs(names: list[str]) -> dict[str, tuple[str, str]]:
    """The original and the mutated lines of each mutant, read off mutmut's mutated sources
    (each mutant is a copy of its function beside the original, ``…__mutmut_orig``)."""
    cache: dict[Path, dict[str, list[str]]] = {}
    out = {}
    for name in names:
        module, _, rest = name.partition(".x")
        path = ROOT / "mutants" / "src" / (module.replace(".", "/") + ".py")
        if path not in cache:
            cache[path] = _functions(path)
        funs = cache[path]
        mutant = "x" + rest
        orig = funs.get(mutant.rsplit("__mutmut_", 1)[0] + "__mutmut_orig", [])
        lines = [ln for ln in difflib.unified_diff(orig, funs.get(mutant, []), lineterm="", n=0)
                 if ln[:1] in "+-" and ln[:3] not in ("+++", "---") and "__mutmut" not in ln]  # fmt: skip
        out[name] = (" / ".join(ln[1:].strip() for ln in lines if ln[0] == "-"),
                     " / ".join(ln[1:].strip() for ln in lines if ln[0] == "+"))  # fmt: skip
    return out


# Equivalent by rule: a change that cannot reach a number, whatever the input.
_NAME = re.compile(r"""(Function|\.sym)\(["'][^"']*["']""")


def _unstrict(line: str) -> str:
    return re.sub(r",\s*\)", ")", re.sub(r",?\s*strict=(True|False|None)", "", line))


def _equivalent_by_rule(before: str, after: str) -> str | None:
    if before == after:  # nothing found to compare: no rule applies
        return None
    if _NAME.sub("NAME", before) == _NAME.sub("NAME", after):
        return "CasADi's name of a symbol or function: printed and code-generated, never computed with"
    if _unstrict(before) == _unstrict(after):
        return "the sequences zipped have equal lengths by construction: zip's strict flag changes nothing"
    return None


def _oracle_run(name: str) -> int:
    """Pass 2: pytest's exit code for the mutant against the oracle tests (mutmut's way: the
    trampoline reads ``MUTANT_UNDER_TEST``, the mutated sources come first on the path)."""
    env = {**_env(), "MUTANT_UNDER_TEST": name, "PYTHONPATH": str(ROOT / "mutants" / "src")}
    cmd = [sys.executable, "-m", "pytest", "-q", "-x", "-m", "oracle", "-p", "no:cacheprovider", "tests"]
    return subprocess.run(cmd, cwd=ROOT / "mutants", env=env, capture_output=True).returncode


def _module(name: str) -> str:
    return name.split(".x")[0].split("ǁ")[0]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resume", action="store_true", help="keep mutmut's results from an earlier run")
    args = ap.parse_args()
    if not args.resume:
        shutil.rmtree(ROOT / "mutants", ignore_errors=True)
    start = time.perf_counter()
    (ROOT / "mutants").mkdir(exist_ok=True)
    with open(ROOT / "mutants" / "mutmut.log", "w") as log:  # its spinner, not for the terminal
        subprocess.run([*MUTMUT, "run", "--max-children", str(os.cpu_count() or 2)], cwd=ROOT, env=_env(),
                       stdout=log, stderr=subprocess.STDOUT, check=False)  # fmt: skip
    codes = _results()
    if args.resume:  # the earlier survivors again, against the tests as they are now
        again = [n for n, c in codes.items() if c not in KILLED]
        with open(ROOT / "mutants" / "mutmut.log", "a") as log:
            subprocess.run([*MUTMUT, "run", "--max-children", str(os.cpu_count() or 2), *again], cwd=ROOT,
                           env=_env(), stdout=log, stderr=subprocess.STDOUT, check=False)  # fmt: skip
        codes = _results()
    pass1 = time.perf_counter() - start
    if not codes:
        print("mutmut produced no results", file=sys.stderr)
        return 2
    equivalent = {e["mutant"]: e for e in tomllib.loads((ROOT / "benchmarks/mutation_equivalent.toml").read_text())
                  .get("equivalent", [])}  # fmt: skip
    survivors = sorted(n for n, c in codes.items() if c not in KILLED)
    rows, stale = [], []
    for n, (before, after) in _diffs(survivors).items():
        eq = equivalent.get(n)
        if eq is not None and eq["mutated"] != after:
            stale.append(n)  # the source moved: the listed reason no longer names this mutant
            eq = None
        rule = _equivalent_by_rule(before, after)
        if eq is None and rule is not None:
            eq = {"reason": rule}
        rows.append({"name": n, "status": STATUS.get(codes[n], str(codes[n])), "before": before, "after": after,
                     "equivalent": eq})  # fmt: skip
    missing = [r["name"] for r in rows if not r["after"]]
    if missing:
        print(f"no mutated line found for {len(missing)} survivors: {', '.join(missing[:5])}", file=sys.stderr)
        return 2
    t2 = time.perf_counter()
    clean = _oracle_run("none")
    if clean != 0:
        print(f"the oracle tests fail on the unmutated code (pytest exit {clean}): no oracle pass", file=sys.stderr)
        return 2
    for i, r in enumerate(rows):
        r["oracle"] = r["equivalent"] is None and _oracle_run(r["name"]) == 1  # 1: a test failed
        print(f"\roracle pass: {i + 1}/{len(rows)}", end="", flush=True)
    print()
    pass2 = time.perf_counter() - t2

    total = len(codes)
    n_eq = sum(r["equivalent"] is not None for r in rows)
    counted = total - n_eq
    killed = total - len(survivors)
    killed_with = killed + sum(r["oracle"] for r in rows)
    per_module = Counter(_module(n) for n in codes)
    surv_module = Counter(_module(r["name"]) for r in rows if r["equivalent"] is None)
    lines = [
        "# Mutation testing of the equations",
        "",
        "`make mutate` (`.venv/bin/python benchmarks/mutation.py`): mutmut "
        f"{_mutmut_version()} over the modules listed in `pyproject.toml` (`[tool.mutmut] only_mutate`), "
        "each mutant run against the tests marked `mutation` that call the mutated function (oracle tests "
        "apart), in CasADi's virtual machine; the survivors then against the tests marked `oracle` (the "
        "numpy loop, Pinocchio). Equivalent mutants (they change no number) are listed in "
        "`benchmarks/mutation_equivalent.toml` with their reasons and not counted.",
        "",
        f"- time: {pass1 / 60:.1f} min for mutmut ({os.cpu_count()} cores), {pass2 / 60:.1f} min for the oracle "
        "pass",
        f"- mutants: {total}, of which {n_eq} equivalent; {counted} counted; mutmut's verdicts: "
        + ", ".join(f"{k} {v}" for k, v in sorted(Counter(STATUS.get(c, VERDICT.get(c, str(c))) for c in codes.values())
                                                    .items())),  # fmt: skip
        f"- killed without the oracle tests: {killed} of {counted} non-equivalent ({100 * killed / counted:.1f} %)",
        f"- killed with them: {killed_with} of {counted} non-equivalent ({100 * killed_with / counted:.1f} %)",
        "",
        "| module | mutants | not killed without oracles (non-equivalent) |",
        "|---|---|---|",
        *(f"| `{m}` | {per_module[m]} | {surv_module[m]} |" for m in sorted(per_module)),
        "",
        "## Survivors",
        "",
        "| mutant | status | original | mutated | killed by an oracle test | equivalent because |",
        "|---|---|---|---|---|---|",
        *(f"| `{r['name']}` | {r['status']} | `{_cell(r['before'])}` | `{_cell(r['after'])}` | "
          f"{'yes' if r['oracle'] else 'no'} | {_cell(r['equivalent']['reason'], None) if r['equivalent'] else ''} |"
          for r in rows),  # fmt: skip
        "",
    ]
    if stale:
        lines += [f"Listed as equivalent but changed since (re-read them): {', '.join(stale)}", ""]
    pct = 100 * killed / counted
    lines.append(f"killed {killed} of {counted} non-equivalent mutants without the oracle tests ({pct:.1f} %)")
    (ROOT / "benchmarks/mutation.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines[6:10]) + "\n" + lines[-1])
    return 0


def _cell(text: str, limit: int | None = 110) -> str:
    return re.sub(r"\|", "\\|", text)[:limit]


def _mutmut_version() -> str:
    from importlib.metadata import version

    return version("mutmut")


if __name__ == "__main__":
    sys.exit(main())
