"""The benchmarks' launch counter (benchmarks.common.count_kernels) on hand-sized programs."""

import jax
import jax.numpy as jnp

from benchmarks.common import count_kernels


def _compiled(length):
    def f(x, w):
        def body(c, _):
            return jnp.tanh(c @ w) + 1.0, None
        return jax.lax.scan(body, x, None, length=length)[0].sum()
    return jax.jit(f).lower(jnp.ones((8, 8)), jnp.ones((8, 8))).compile().as_text()


def test_loop_bodies_count_once_per_trip():
    three, six = count_kernels(_compiled(3)), count_kernels(_compiled(6))
    per_trip = (six["total"] - three["total"]) / 3
    assert per_trip == int(per_trip) >= 2  # at least the matmul and the tanh + 1
    assert 0 < three["total"] - 3 * per_trip == six["total"] - 6 * per_trip  # the rest is fixed
