"""Compile CasADi functions to native code, cached on disk and in memory.

A function is code-generated to C, compiled with the system C compiler (``$CC`` or ``cc``) into
a shared library named by the hash of its source, and loaded with ``casadi.external``. The same
structure therefore compiles once per machine; concurrent processes write atomically. Where no
compiler works, or ``ELSYNC_JIT=0``, the function runs in CasADi's virtual machine after a
one-line warning.
"""

from __future__ import annotations

import hashlib
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path

import casadi as ca

try:
    import fcntl
except ImportError:  # (Windows: no lock, as before)
    fcntl = None

from elsync._caches import register_mapping

# hidden visibility (CASADI_SYMBOL_EXPORT keeps the entry points): CasADi's generated helpers
# (casadi_fabs, casadi_sq) are extern, so under -fPIC every call went through the PLT; inlined,
# a ship run is 5 % faster, bit for bit equal
# -ffp-contract=off: no a*b+c fused into one rounding where the target has FMA (gcc's default
# otherwise), so that a run's numbers do not depend on $CC's -march, and SIMD lanes
# (elsync.sim.lanes) give the same bits
# -Wl,-Bsymbolic (ELF): a library's calls to its own exported functions bound to them at link
# time (every leader's pass is one name, elsync_lead: through the PLT, a library loaded earlier
# with RTLD_GLOBAL would have run in its place); the code and its numbers are the same
# -O1: a loop's step is straight-line arithmetic, which -O2 compiled no faster code from, in
# more time: a Puma's leader 8 s against 4 s (gcc's -O2 register allocation grows faster than
# the function; 19 µs a right-hand side either way), a ship's loop 0.35 s against 0.27 s to build
# and compile, its run 3.30 against 3.09 ms (a planar arm's 12.2 against 12.0 ms), the same bits
COMMON_FLAGS = ("-fPIC", "-shared", "-fno-fast-math", "-ffp-contract=off", "-fvisibility=hidden",
                "-DGCC_HASCLASSVISIBILITY",
                *(("-Wl,-Bsymbolic",) if sys.platform.startswith("linux") else ()))  # fmt: skip
FLAGS = ("-O1", *COMMON_FLAGS)
_memory: dict[str, tuple[list[ca.Function], Path]] = {}
register_mapping(_memory)
_warned: set[str] = set()  # what was said instead, once each


def cache_dir() -> Path:
    root = os.environ.get("ELSYNC_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "elsync"
    )
    path = Path(root) / "jit"
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # (a file there, or no right to write)
        from elsync.errors import InputError

        named = "ELSYNC_CACHE_DIR" if os.environ.get("ELSYNC_CACHE_DIR") else "the compile cache (XDG_CACHE_HOME)"
        raise InputError(f"{named}: cannot make the folder {path} ({exc.strerror or exc}); point "
                         "ELSYNC_CACHE_DIR at a folder this user may write") from None
    return path


def jit_enabled() -> bool:
    return os.environ.get("ELSYNC_JIT", "1") not in ("0", "false", "no")


def compiler() -> list[str] | None:
    cc = os.environ.get("CC", "cc")
    parts = shlex.split(cc)
    return parts if parts and shutil.which(parts[0]) else None


_source_digest: str | None = None


def package_digest() -> str:
    """elsync's own source (and CasADi's version), hashed: what a result was computed by."""
    return _package_digest()


def _package_digest() -> str:
    """Hash of elsync's own source: a structure tag is only valid for the code that built it."""
    global _source_digest
    if _source_digest is None:
        root = Path(__file__).resolve().parent.parent
        h = hashlib.sha256(ca.__version__.encode())
        for path in sorted(root.rglob("*.py")):
            h.update(path.read_bytes())
        _source_digest = h.hexdigest()
    return _source_digest


def tagged_library(name: str, tag: str) -> Path:
    digest = hashlib.sha256((_package_digest() + tag + " ".join(FLAGS)).encode()).hexdigest()[:20]
    return cache_dir() / f"{name}_t{digest}.so"


def load_tagged(names: list[str], tag: str) -> tuple[list[ca.Function], Path] | None:
    """Functions compiled earlier for the structure ``tag`` (skips building the expressions),
    and their library."""
    if not jit_enabled():
        return None
    lib = tagged_library(names[0], tag)
    funs = _external(names, lib) if lib.exists() else None
    return (funs, lib) if funs is not None else None


def _external(names: list[str], lib: Path) -> list[ca.Function] | None:
    """The functions ``names`` of ``lib``, or None where it is a damaged file (truncated,
    overwritten: removed, to be built again; it stopped every run until removed by hand). A
    library that fails to load for another reason (no memory, a noexec cache) is not touched:
    its error is raised."""
    try:
        return [ca.external(n, str(lib)) for n in names]
    except RuntimeError:
        if _remove_damaged(lib):
            return None
        raise


def _remove_damaged(lib: Path) -> bool:
    """Whether ``lib`` is no shared library at all (shorter than a header, or without the ELF
    or Mach-O magic), removed if so; one it cannot read or remove is left (False)."""
    try:
        with open(lib, "rb") as f:
            head = f.read(64)
    except OSError:
        return False
    magics = (b"\x7fELF", b"\xfe\xed\xfa\xce", b"\xfe\xed\xfa\xcf", b"\xce\xfa\xed\xfe", b"\xcf\xfa\xed\xfe")
    if len(head) == 64 and head.startswith(magics):
        return False
    try:
        lib.unlink(missing_ok=True)
    except OSError:  # (a read-only cache: it stays, and the load's error is raised)
        return False
    return True


_meanwhile = threading.local()


@contextmanager
def while_compiling(work: Callable[[], None]) -> Iterator[None]:
    """``work()`` done by this thread while the first C compilers started in the block run (it
    would wait for them otherwise), at most once; not at all where nothing is compiled (an error
    of ``work`` is not raised here: the caller meets it where it needs what ``work`` did). For
    example ``elsync run``'s import of xarray, which the run's dataset needs after it: 0.4 s of
    a first run, beside its 0.2 s of gcc."""
    _meanwhile.work = [*getattr(_meanwhile, "work", ()), work]
    try:
        yield
    finally:
        if work in _meanwhile.work:
            _meanwhile.work.remove(work)


def compile_functions(funs: list[ca.Function], tag: str | None = None,
                      extra: str = "") -> tuple[list[ca.Function], Path | None]:  # fmt: skip
    """``(native funs, library)`` from one shared library, or ``(funs, None)`` when compiling is
    off or impossible. ``extra``: C code appended to the generated source (it may call the
    generated functions). With a ``tag`` the library is also stored under it, for
    :func:`load_tagged`."""
    return compile_many([(funs, tag, extra)])[0]


def compile_many(jobs: list[tuple[list[ca.Function], str | None, str]]) -> list[tuple[list[ca.Function], Path | None]]:
    """:func:`compile_functions` of each ``(funs, tag, extra)``, the C compilers running side by
    side (a split loop's leader and rest: a first Puma run waited 9 s for two gcc of 4 s)."""
    if not jit_enabled():
        return [(funs, None) for funs, _, _ in jobs]
    built = []  # (name, source, flags, digest) of each job
    for funs, _, extra in jobs:
        cg = ca.CodeGenerator(f"{funs[0].name()}.c", {"with_header": False})
        for fun in funs:
            cg.add(fun)
        source = cg.dump() + extra
        built.append((funs[0].name(), source, FLAGS, _digest(source, FLAGS)))
    todo = [job for job in built if job[3] not in _memory]  # (else compiled in this process, maybe for another tag)
    with ThreadPoolExecutor(max(len(todo), 1)) as pool:  # (gcc in subprocesses: the threads only wait)
        results = pool.map(lambda job: _build(*job[:3]), todo)  # (submitted at once)
        while todo and getattr(_meanwhile, "work", None):
            try:
                _meanwhile.work.pop()()
            except Exception:  # noqa: BLE001, S110 - the work's error is its caller's, met where it needs the work
                pass
        libs = dict(zip((job[3] for job in todo), results, strict=True))
    out = []
    for (funs, tag, _), (name, source, flags, digest) in zip(jobs, built, strict=True):
        if digest not in _memory:
            lib, names = libs[digest], [f.name() for f in funs]
            native = _external(names, lib) if isinstance(lib, Path) else None
            if isinstance(lib, Path) and native is None:  # (a damaged library in the cache, removed: built again)
                lib = _build(name, source, flags)
                native = _external(names, lib) if isinstance(lib, Path) else None
                if native is None and isinstance(lib, Path):
                    lib = OSError(f"what the compiler wrote, {lib}, is no shared library")
            if native is None:  # (said here, not in the thread: the warning names its caller)
                _unavailable(lib, VM)
                out.append((funs, None))
                continue
            _memory[digest] = native, lib
        compiled, lib = _memory[digest]
        store_tagged(lib, name, tag)
        out.append((compiled, lib))
    return out


def _digest(source: str, flags: tuple[str, ...]) -> str:
    return hashlib.sha256((source + " ".join(flags) + ca.__version__).encode()).hexdigest()[:20]


VM = "running in CasADi's virtual machine (slower)"


def build_library(name: str, source: str, flags: tuple[str, ...] = FLAGS, instead: str = VM) -> Path | None:
    """The shared library of C ``source`` compiled with ``flags``, cached on disk by their hash
    (written atomically: concurrent processes may build the same one); None, after a one-line
    warning the first time (saying what is done ``instead``), where no C compiler works."""
    lib = _build(name, source, flags)
    if isinstance(lib, Path) and not _loads(lib):  # (a damaged library in the cache, removed: built again)
        lib = _build(name, source, flags)
        if isinstance(lib, Path) and not _loads(lib):
            lib = OSError(f"what the compiler wrote, {lib}, is no shared library")
    if isinstance(lib, Path):
        return lib
    _unavailable(lib, instead)
    return None


def _loads(lib: Path) -> bool:
    """Whether the shared library ``lib`` loads; a damaged one is removed (:func:`_remove_damaged`),
    another's loader error raised."""
    import ctypes

    try:
        ctypes.CDLL(str(lib))
        return True
    except OSError:
        if _remove_damaged(lib):
            return False
        raise


def _build(name: str, source: str, flags: tuple[str, ...]) -> Path | Exception:
    """:func:`build_library`'s library, or the error that stopped its compiler (not warned of)."""
    lib = cache_dir() / f"{name}_{_digest(source, flags)}.so"
    if lib.exists():
        return lib
    with _building(lib):
        return lib if lib.exists() else _compile(lib, source, flags)


@contextmanager
def _building(lib: Path, wait: float = 300.0) -> Iterator[None]:
    """``lib``'s lock held while it is compiled: processes that need the same library (a sweep's
    or the findings' workers starting on one structure) wait for the first one's compiler rather
    than run their own (a cold study compiled six libraries twice). Without a lock (no fcntl, a
    file system that has none) or after ``wait`` seconds, compile anyway: a library is written
    atomically either way."""
    lock = lib.with_suffix(".lock")
    fd = _lock_file(lock)
    if fd is None:
        yield
        return
    held = False
    try:
        deadline = time.monotonic() + wait
        while not lib.exists():  # (built meanwhile: the body finds it)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                held = True
                break
            except BlockingIOError:
                if time.monotonic() > deadline:
                    break
                time.sleep(0.02)
            except OSError:  # (no locks here)
                break
        yield
        if held and lib.exists():  # (after a failure the file stays: the one lock of everyone who tries again)
            lock.unlink(missing_ok=True)
    finally:
        os.close(fd)


def _lock_file(lock: Path) -> int | None:
    """A descriptor of ``lock`` to take it with (read-only where another user's it is), or None."""
    if fcntl is None:
        return None
    for flags in (os.O_CREAT | os.O_RDWR, os.O_RDONLY):
        try:
            return os.open(lock, flags, 0o644)
        except OSError:
            continue
    return None


def _compile(lib: Path, source: str, flags: tuple[str, ...]) -> Path | Exception:
    """``source`` compiled with ``flags`` into ``lib`` (atomically), or the compiler's error."""
    cc = compiler()
    try:
        if cc is None:
            raise OSError("no C compiler found (set CC)")
        with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:
            src = Path(tmp) / "f.c"
            src.write_text(source)
            out = Path(tmp) / "f.so"
            subprocess.run([*cc, *flags, str(src), "-o", str(out), "-lm"], check=True,
                           capture_output=True, text=True)  # fmt: skip
            os.replace(out, lib)
    except (OSError, subprocess.CalledProcessError) as exc:
        return exc
    return lib


def _unavailable(exc: Exception, instead: str) -> None:
    """The one-line warning, once for each ``instead``, that compiling failed."""
    if instead not in _warned:
        detail = getattr(exc, "stderr", None) or str(exc)
        warnings.warn(
            f"elsync: C compilation unavailable, {instead}: "
            f"{detail.strip().splitlines()[-1] if detail.strip() else exc}",
            RuntimeWarning,
            stacklevel=4,
        )
        _warned.add(instead)


def store_tagged(lib: Path, name: str, tag: str | None) -> None:
    """Keep ``lib`` under the structure ``tag`` too (atomically), for :func:`load_tagged`."""
    if tag is None:
        return
    tagged = tagged_library(name, tag)
    if not tagged.exists():
        tmp = tagged.with_suffix(f".{os.getpid()}.{threading.get_ident()}.tmp")  # (threads of a Dask worker)
        shutil.copyfile(lib, tmp)
        os.replace(tmp, tagged)
