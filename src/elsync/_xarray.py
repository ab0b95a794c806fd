"""xarray without importing dask.array before anyone uses it.

xarray checks every array it wraps against ``dask.array.Array`` and, with dask installed (a
dependency here, for sweeps), imports dask.array to get that type: 0.6–0.8 s of a first run's
dataset, where no array is a dask one. Nothing can be an instance of ``dask.array.Array`` before
``dask.array`` has been imported, so the answer until then is "no dask array type": that is
what :func:`defer_dask` tells xarray, and once anything (the user, xarray's chunking) has
imported ``dask.array``, its ``Array`` is the type again. Likewise xarray's question whether an
array is a dask collection, which imports dask itself, is answered for numpy arrays (never one)
without it. xarray's behaviour is unchanged
(``tests/sim/test_cf.py`` checks dask arrays in a dataset after it).
"""

from __future__ import annotations

import importlib
import importlib.util
import sys

import numpy as np

_done = False


def defer_dask() -> None:
    """Give xarray's duck-array cache a "dask" entry that imports nothing until dask.array is
    loaded (once per process; nothing where xarray's internals are not those expected, or where
    xarray already looked dask up)."""
    global _done
    if _done:
        return
    _done = True
    try:
        from xarray.namedarray import pycompat
    except ImportError:
        return
    cache = getattr(pycompat, "_cached_duck_array_modules", None)
    base = getattr(pycompat, "DuckArrayModule", None)
    if not isinstance(cache, dict) or base is None or "dask" in cache or importlib.util.find_spec("dask") is None:
        return

    class DaskWhenLoaded(base):
        """xarray's record of the dask module, read when asked."""

        available = True

        def __init__(self) -> None:  # (the base's imports dask.array)
            pass

        @property
        def module(self):  # type: ignore[override]
            return importlib.import_module("dask")

        @property
        def version(self):  # type: ignore[override]
            return pycompat.Version(self.module.__version__)

        @property
        def type(self):  # type: ignore[override]
            array = sys.modules.get("dask.array")
            return (array.Array,) if array is not None and hasattr(array, "Array") else ()

    cache["dask"] = DaskWhenLoaded()

    from xarray.namedarray import utils

    original = getattr(utils, "is_dask_collection", None)
    if callable(original):

        def is_dask_collection(x: object) -> bool:
            # a numpy array is never one: answered without importing dask (0.2 s of a first
            # dataset, where xarray asks it of every array it wraps)
            return False if isinstance(x, np.ndarray) else original(x)

        utils.is_dask_collection = is_dask_collection
