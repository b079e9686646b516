"""Test configuration: strict numerics, CPU, small sizes, one compilation cache per run.

Many tests compile the same programs (the presets' kernels at the synthetic
clip's size, in this process and in the CLI / sweep subprocesses), so the run
shares JAX's persistent compilation cache: a fresh temporary directory per
test run (never the user's cache), passed to subprocesses and pytest-xdist
workers through the environment, removed at the end of the run.
"""

import os
import shutil
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# The process that makes the cache owns it; xdist workers and subprocesses inherit the variable.
_OWN_CACHE = None
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    _OWN_CACHE = os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="jaxsal-tests-xla-")
# every program is worth caching here (the default skips those compiled in under a second)
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")
# The commands run here (in this process and in subprocesses) do not turn on the store of exported
# programs (jaxsal.exported): each test gives them a fresh cache folder, so programs traced through a
# store would compile anew in every test instead of coming from this process's jit caches or the
# run's shared compilation cache. tests/test_exported.py and test_cli turn it on where they test it.
os.environ.setdefault("JAXSAL_EXPORTED", "0")

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_numpy_rank_promotion", "raise")

# A worker of the suite compiles hundreds of small programs; jaxsal.program_memory would drop them all
# at half of vm.max_map_count, which would make the tests that count compilations depend on how many
# tests ran before them in the worker. The suite drops only near the limit (where the alternative is
# LLVM failing); tests/test_program_memory.py sets the fraction it tests.
from jaxsal import program_memory  # noqa: E402

program_memory.FRACTION = 0.9


def pytest_unconfigure(config):
    if _OWN_CACHE:
        shutil.rmtree(_OWN_CACHE, ignore_errors=True)


# The modules that take longest (subprocess sweeps, full-mode compiles) go first, so that
# pytest-xdist's loadscope hands them out at the start and the workers finish together.
_SLOW_FIRST = ("test_sweep.py", "test_sweep_cli.py", "test_tune_cli.py", "test_tune.py", "test_full_tracker.py",
               "test_cli.py", "test_tracker.py", "test_appearance.py", "test_reference.py", "test_doctests.py")


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(_SLOW_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


@pytest.fixture(autouse=True)
def _exported_store_as_it_was():
    """A command run in-process turns on the store of exported programs (jaxsal.exported) with its
    cache; later tests in the worker get the store as it was (off), whatever ran before them."""
    from jaxsal import exported

    before = exported.directory()
    yield
    if exported.directory() != before:
        if before is None:
            exported.disable()
        else:
            exported.enable(before)
