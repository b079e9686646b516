"""Re-detection's saliency peaks: the separable max filter against ``lax.reduce_window``."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import lax

from jaxsal.redetect import saliency_peaks


def reduce_window_peaks(s, k, radius):
    """What ``saliency_peaks`` computed before the separable filter: a (2r+1)^2 ``reduce_window``."""
    size = 2 * radius + 1
    local_max = lax.reduce_window(s, -jnp.inf, lax.max, (size, size), (1, 1), "SAME")
    scored = jnp.where((s >= local_max) & (s > 0), s, -jnp.inf).reshape(-1)
    values, idx = lax.top_k(scored, k)
    w = s.shape[1]
    return jnp.stack([(idx % w).astype(jnp.float32) + 0.5, (idx // w).astype(jnp.float32) + 0.5], -1), values


@pytest.mark.parametrize("shape, radius", [((72, 128), 2), ((9, 7), 1), ((5, 5), 3), ((2, 40), 2)])
@pytest.mark.parametrize("kind", ["noise", "plateaus", "with_nan"])
def test_peaks_equal_the_reduce_window_version(shape, radius, kind):
    rng = np.random.default_rng(sum(shape) + radius)
    s = rng.random(shape, dtype=np.float32)
    if kind == "plateaus":  # ties: equal neighbours are all peaks, top_k's order decides
        s = np.round(s * 4) / 4
    if kind == "with_nan":
        s[rng.random(shape) < 0.05] = np.nan
        s[rng.random(shape) < 0.05] = -np.inf
    k = min(8, s.size)
    got = jax.jit(saliency_peaks, static_argnums=1, static_argnames="radius")(jnp.asarray(s), k, radius=radius)
    want = reduce_window_peaks(jnp.asarray(s), k, radius)
    np.testing.assert_array_equal(np.asarray(got[0]), np.asarray(want[0]))
    np.testing.assert_array_equal(np.asarray(got[1]), np.asarray(want[1]))


def test_a_peak_is_the_maximum_of_its_neighbourhood():
    s = np.zeros((20, 20), np.float32)
    s[5, 5], s[5, 7], s[15, 12] = 0.9, 0.8, 0.5  # (5, 7) is within radius 2 of the stronger (5, 5)
    xy, values = saliency_peaks(jnp.asarray(s), 3, radius=2)
    np.testing.assert_array_equal(np.asarray(xy[:2]), [[5.5, 5.5], [12.5, 15.5]])
    np.testing.assert_array_equal(np.asarray(values), np.array([0.9, 0.5, -np.inf], np.float32))
