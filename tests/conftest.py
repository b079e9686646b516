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
_OWN_CACHE = "JAX_COMPILATION_CACHE_DIR" not in os.environ
if _OWN_CACHE:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="jaxsal-tests-xla-")
    os.environ["JAXSAL_TESTS_OWN_CACHE"] = os.environ["JAX_COMPILATION_CACHE_DIR"]
# every program is worth caching here (the default skips those compiled in under a second)
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")

import jax  # noqa: E402

jax.config.update("jax_numpy_rank_promotion", "raise")


def pytest_unconfigure(config):
    # The process that made the cache removes it (xdist workers inherit the variable, not the ownership).
    own = os.environ.get("JAXSAL_TESTS_OWN_CACHE")
    if _OWN_CACHE and own and not hasattr(config, "workerinput"):
        shutil.rmtree(own, ignore_errors=True)
