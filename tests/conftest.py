import os

import pytest


@pytest.fixture(scope="session", autouse=True)
def _jit_cache(tmp_path_factory):
    """One compile cache for the whole session (shared by every test that builds a loop)."""
    os.environ.setdefault("ELSYNC_CACHE_DIR", str(tmp_path_factory.mktemp("jit")))
