"""Gradient orientation bins and magnitudes against NumPy, and the HOG-like box descriptor."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxsal.gradient import orientation_bins
from jaxsal.histogram import box_cell_sums, box_gradient_histogram, cell_of, grid_samples, square_samples
from jaxsal.synthetic import textured_image


def _ref(img, n):
    p = np.pad(img.astype(np.float64), 1, mode="edge")
    gx = 0.5 * (p[1:-1, 2:] - p[1:-1, :-2])
    gy = 0.5 * (p[2:, 1:-1] - p[:-2, 1:-1])
    theta = np.mod(np.arctan2(gy, gx), np.pi)
    return np.clip(np.floor(theta * n / np.pi).astype(int), 0, n - 1), np.hypot(gx, gy), theta


@pytest.mark.parametrize("n", [4, 9])
def test_orientation_bins_match_numpy(n):
    img = textured_image(1, 40, 56).mean(axis=-1) / 255.0
    bins, mag = orientation_bins(jnp.asarray(img, jnp.float32), n)
    rb, rm, theta = _ref(img, n)
    np.testing.assert_allclose(mag, rm, atol=1e-5)
    # Bins agree wherever there is a gradient, except within float32 round-off of a bin
    # edge (pi is the same orientation as 0: a horizontal edge lands in the first or last bin).
    pos = theta * n / np.pi
    edge = np.abs(pos - np.round(pos)) < 1e-4
    strong = (rm > 1e-3) & ~edge
    np.testing.assert_array_equal(np.asarray(bins)[strong], rb[strong])
    assert strong.mean() > 0.5


def test_box_cell_sums_equal_a_loop():
    rng = np.random.default_rng(0)
    bins = rng.integers(0, 5, (30, 40)).astype(np.int32)
    weights = rng.uniform(size=(30, 40)).astype(np.float32)
    box = np.array([20.3, 14.8, 17.0, 13.0], np.float32)
    for square, (offs, wts) in ((False, grid_samples(8)), (True, square_samples(8))):
        cells = cell_of(offs, 2)
        ref = np.zeros((4, 5))
        for (u, v), w, c in zip(offs, wts, cells):
            x, y = int(np.floor(box[0] + box[2] * u)), int(np.floor(box[1] + box[3] * v))
            ref[c, bins[y, x]] += w * weights[y, x]
        got = box_cell_sums(bins, box, n_bins=5, grid=8, cells=2, square=square, weight_map=weights)
        np.testing.assert_allclose(got, ref, rtol=1e-5)


def test_cells_follow_the_layout():
    offs, _ = square_samples(4)
    np.testing.assert_array_equal(cell_of(offs, 2).reshape(4, 4), [[0, 0, 1, 1], [0, 0, 1, 1], [2, 2, 3, 3], [2, 2, 3, 3]])


def test_gradient_descriptor_is_normalised_and_sees_structure():
    ori = jnp.zeros((20, 20), jnp.int32).at[:, 10:].set(1)  # left half orientation 0, right half 1
    mag = jnp.ones((20, 20))
    d = np.asarray(box_gradient_histogram(ori, mag, jnp.array([10.0, 10.0, 20.0, 20.0]), n_orientations=2, grid=8, cells=2))
    np.testing.assert_allclose(d.sum(), 1.0, atol=1e-6)
    # cells 0, 2 (left) hold orientation 0; cells 1, 3 (right) orientation 1
    np.testing.assert_allclose(d.reshape(4, 2), [[0.25, 0], [0, 0.25], [0.25, 0], [0, 0.25]], atol=1e-6)
    flat = box_gradient_histogram(ori, jnp.zeros((20, 20)), jnp.array([10.0, 10.0, 20.0, 20.0]), n_orientations=2, grid=8, cells=2)
    np.testing.assert_array_equal(flat, 0.0)  # no gradient: all zeros, no NaN
