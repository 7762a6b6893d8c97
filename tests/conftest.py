"""Shared test setup: CPU only, float32 defaults, small fixtures.

Most of the suite's time is XLA compiling small programs, and many tests build the same ones
(make_train makes fresh closures, so jit's in-memory cache cannot see the repeats): a
persistent compilation cache for the session, shared with the subprocesses the tests launch,
compiles each program once. It lives in a fresh temporary folder, so a run never reads a
cache it did not write.
"""

import os
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="beag_jax_test_cache_")
    os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
    os.environ["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"] = "0"

import jax  # noqa: E402
import pytest  # noqa: E402


@pytest.fixture
def key():
    return jax.random.key(0)
