import os

import pytest

# Under mutmut (`make mutate`) every test builds its closed loops from nothing: a loop cached by
# an earlier test was built by the unmutated code, and mutmut picks the tests to run for a
# mutant by the functions each test itself called.
MUTATION = "MUTANT_UNDER_TEST" in os.environ
if MUTATION:  # the same examples for every mutant
    from hypothesis import settings

    settings.register_profile("mutation", derandomize=True, database=None)
    settings.load_profile("mutation")


@pytest.fixture(scope="session", autouse=True)
def _jit_cache(tmp_path_factory):
    """One compile cache for the whole session (shared by every test that builds a loop)."""
    os.environ.setdefault("ELSYNC_CACHE_DIR", str(tmp_path_factory.mktemp("jit")))


@pytest.fixture(autouse=MUTATION)
def _fresh_caches():
    from elsync._caches import clear_caches

    clear_caches()


def shared(fixture_name: str, config) -> str:
    """The scope of a fixture shared by a module's tests (its runs computed once), per test
    under mutmut (see ``MUTATION``): ``@pytest.fixture(scope=shared)``."""
    return "function" if MUTATION else "module"
