"""Kernel-weighted box histograms (eqs. 4-5) and Bhattacharyya against NumPy references."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxsal.color import hsi_bin_indices, rgb_to_hsi
from jaxsal.histogram import (
    bhattacharyya,
    bhattacharyya_distance,
    box_histogram,
    box_histograms,
    grid_samples,
    ring_samples,
    saliency_bin_indices,
)
from jaxsal.synthetic import textured_image


def full_pixel_histogram(bin_map, box, n_bins):
    """Eq. 5 over every pixel whose centre lies in the box, exact Epanechnikov kernel (NumPy loop)."""
    cx, cy, w, h = box
    hist = np.zeros(n_bins)
    height, width = bin_map.shape
    for j in range(height):
        for i in range(width):
            u = (i + 0.5 - cx) / (w / 2)
            v = (j + 0.5 - cy) / (h / 2)
            r2 = u * u + v * v
            if r2 < 1:
                hist[bin_map[j, i]] += 1 - r2
    return hist / hist.sum()


@pytest.fixture(scope="module")
def natural():
    img = textured_image(7, 120, 160)
    return np.asarray(hsi_bin_indices(rgb_to_hsi(img)))


def _sampling_bound(hist_ref, grid):
    """Expected Bhattacharyya distance of a K-sample kernel-weighted estimate of a histogram.

    For a multinomial estimate from n effective samples of a distribution with m
    occupied bins, 1 - BC ~ (m - 1) / (8 n). Stratified grid sampling on a
    spatially correlated image does better than this; it does not do worse.
    """
    _, w = grid_samples(grid)
    n_eff = w.sum() ** 2 / np.sum(w**2)
    m = np.count_nonzero(hist_ref > 1e-4)
    return np.sqrt(max(m - 1, 1) / (8 * n_eff))


# Small target-sized boxes: the 24 x 24 grid estimate is within 0.05 of the
# exact full-pixel histogram (the criterion). For large boxes with many
# occupied bins 0.05 is below what any 452-sample estimate can reach; see below.
@pytest.mark.parametrize("box", [(80, 60, 40, 30), (40, 50, 16, 22), (60, 40, 9, 13)])
def test_grid_histogram_close_to_full_pixel(natural, box):
    ref = full_pixel_histogram(natural, box, 256)
    grid = np.asarray(box_histogram(natural, jnp.array(box, jnp.float32), n_bins=256, grid=24))
    assert float(bhattacharyya_distance(grid, ref)) < 0.05


# Any box: the grid is a sample, so its error is a sampling error; it must not
# exceed the multinomial bound and must shrink as G grows.
@pytest.mark.parametrize("box", [(80, 60, 40, 30), (60, 40, 9, 13), (120.5, 30.2, 47.0, 35.5), (100, 70, 90, 70),
                                 (81.3, 58.7, 55.5, 31.2), (80, 60, 150, 110)])
def test_grid_histogram_error_is_sampling_error(natural, box):
    ref = full_pixel_histogram(natural, box, 256)
    dist = {g: float(bhattacharyya_distance(box_histogram(natural, jnp.array(box, jnp.float32), n_bins=256, grid=g), ref)) for g in (12, 24, 48)}
    assert dist[24] < _sampling_bound(ref, 24)
    assert dist[48] < dist[24] < dist[12]


def test_grid_histogram_equals_exact_sum_over_samples(natural):
    """The grid estimate is exactly the kernel-weighted sum over its samples (independent loop)."""
    box = np.array([70.2, 50.9, 33.0, 41.0])
    offs, wts = grid_samples(8)
    hist = np.zeros(256)
    for (u, v), k in zip(offs, wts):
        x, y = int(np.floor(box[0] + box[2] * u)), int(np.floor(box[1] + box[3] * v))
        hist[natural[y, x]] += k
    np.testing.assert_allclose(box_histogram(natural, box.astype(np.float32), n_bins=256, grid=8), hist / hist.sum(), atol=1e-6)


def test_grid_samples_kernel():
    offs, w = grid_samples(24)
    r2 = (2 * offs[:, 0]) ** 2 + (2 * offs[:, 1]) ** 2
    np.testing.assert_allclose(w, 1 - r2, atol=1e-6)
    assert np.all(r2 < 1) and np.all(np.abs(offs) < 0.5)
    assert 0.75 * 24**2 < len(w) < 0.8 * 24**2  # pi/4 of the grid is inside the ellipse


def test_out_of_frame_samples_contribute_nothing():
    bins = np.zeros((20, 20), np.int32)
    bins[:, 10:] = 1
    # Box centred on the left border: half its samples are outside; those must not
    # be clamped onto column 0 (bin 0) — only the inside half counts.
    inside = np.asarray(box_histogram(bins, jnp.array([0.0, 10.0, 8.0, 8.0]), n_bins=2, grid=16))
    np.testing.assert_allclose(inside, [1.0, 0.0])
    right = np.asarray(box_histogram(bins, jnp.array([20.0, 10.0, 8.0, 8.0]), n_bins=2, grid=16))
    np.testing.assert_allclose(right, [0.0, 1.0])


@pytest.mark.parametrize("box", [(-50.0, 10.0, 8.0, 8.0), (10.0, 500.0, 8.0, 8.0), (-1.0, -1.0, 1.5, 1.5)])
def test_box_wholly_outside_is_all_zero(box):
    bins = np.zeros((20, 20), np.int32)
    h = np.asarray(box_histogram(bins, jnp.array(box), n_bins=4, grid=8))
    np.testing.assert_array_equal(h, np.zeros(4))
    assert float(bhattacharyya_distance(h, np.full(4, 0.25))) == 1.0


def test_zero_area_box_reads_centre_pixel():
    bins = np.arange(25, dtype=np.int32).reshape(5, 5)
    h = np.asarray(box_histogram(bins, jnp.array([2.5, 3.5, 0.0, 0.0]), n_bins=25, grid=8))
    assert np.all(np.isfinite(h)) and h[3 * 5 + 2] == pytest.approx(1.0)


@pytest.mark.parametrize("shape", [(1, 1), (2, 3), (5, 1)])
def test_tiny_maps(shape):
    bins = np.zeros(shape, np.int32)
    h = np.asarray(box_histogram(bins, jnp.array([0.5, 0.5, 1.0, 1.0]), n_bins=3, grid=4))
    np.testing.assert_allclose(h, [1.0, 0.0, 0.0])


def test_plain_jit_vmap_agree(natural):
    rng = np.random.default_rng(0)
    boxes = np.column_stack([rng.uniform(-10, 170, 12), rng.uniform(-10, 130, 12), rng.uniform(0, 60, 12), rng.uniform(0, 60, 12)]).astype(np.float32)
    loop = np.stack([np.asarray(box_histogram(natural, b, n_bins=256, grid=12)) for b in boxes])
    fn = functools.partial(box_histogram, n_bins=256, grid=12)
    np.testing.assert_allclose(jax.jit(fn)(natural, boxes[0]), loop[0], atol=1e-6)
    np.testing.assert_allclose(jax.vmap(fn, in_axes=(None, 0))(natural, boxes), loop, atol=1e-6)
    np.testing.assert_allclose(box_histograms(natural, boxes, n_bins=256, grid=12), loop, atol=1e-6)


def test_saliency_bins():
    s = np.array([0.0, 0.0624, 0.0625, 0.5, 0.999, 1.0, -0.1, 1.2], np.float32)
    np.testing.assert_array_equal(saliency_bin_indices(s, 16), [0, 0, 1, 8, 15, 15, 0, 15])


def test_bhattacharyya_reference():
    rng = np.random.default_rng(1)
    p, q = rng.dirichlet(np.ones(16)), rng.dirichlet(np.ones(16))
    bc = np.sum(np.sqrt(p * q))
    np.testing.assert_allclose(bhattacharyya(p, q), bc, rtol=1e-6)
    np.testing.assert_allclose(bhattacharyya_distance(p, q), np.sqrt(1 - bc), rtol=1e-5)
    # BC > 1 from round-off: distance 0, not NaN
    assert float(bhattacharyya_distance(p * (1 + 1e-6), p * (1 + 1e-6))) == 0.0
    assert float(bhattacharyya_distance(np.zeros(4), np.zeros(4))) == 1.0


def test_bad_shapes():
    with pytest.raises(ValueError, match="box must have shape"):
        box_histogram(np.zeros((4, 4), np.int32), jnp.zeros(3), n_bins=2)
    with pytest.raises(ValueError, match="bin_map must be 2-D"):
        box_histogram(np.zeros((4, 4, 1), np.int32), jnp.zeros(4), n_bins=2)
    with pytest.raises(ValueError, match=r"boxes must have shape \(N, 4\)"):
        box_histograms(np.zeros((4, 4), np.int32), jnp.zeros((3, 5)), n_bins=2)


_coord = st.floats(-40, 80, allow_nan=False, width=32)
_size = st.floats(0, 60, allow_nan=False, width=32)


@settings(max_examples=40, deadline=None)
@given(st.tuples(_coord, _coord, _size, _size), st.integers(0, 2**31 - 1))
def test_histogram_sums_to_one_or_zero_property(box, seed):
    bins = np.random.default_rng(seed).integers(0, 8, (24, 32)).astype(np.int32)
    h = np.asarray(box_histogram(bins, jnp.array(box, jnp.float32), n_bins=8, grid=6))
    assert np.all(np.isfinite(h)) and np.all(h >= 0)
    total = h.sum()
    assert total == pytest.approx(1.0, abs=1e-5) or total == 0.0
    cx, cy, w, h_ = box
    if 0 <= cx < 32 and 0 <= cy < 24:  # the centre sample is inside: never empty
        assert total == pytest.approx(1.0, abs=1e-5)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 40))
def test_bhattacharyya_symmetric_in_unit_interval(seed, m):
    rng = np.random.default_rng(seed)
    p, q = rng.dirichlet(np.ones(m) * 0.3), rng.dirichlet(np.ones(m) * 0.3)
    a, b = float(bhattacharyya(p, q)), float(bhattacharyya(q, p))
    assert a == b and 0.0 <= a <= 1.0
    d1, d2 = float(bhattacharyya_distance(p, q)), float(bhattacharyya_distance(q, p))
    assert d1 == d2 and 0.0 <= d1 <= 1.0


def test_narrow_bin_maps_give_the_same_histograms(natural):
    """The kernel stores bin maps as uint8 / uint16 (kernel.bin_dtype); the histograms widen each
    gathered index, so they equal those of the int32 map."""
    from jaxsal.histogram import box_cell_sums

    boxes = jnp.array([[80.0, 60.0, 50.0, 40.0], [5.0, 110.0, 30.0, 30.0], [150.0, 10.0, 60.0, 70.0]])
    wide, narrow = jnp.asarray(natural, jnp.int32), jnp.asarray(natural, jnp.uint8)
    for ring in (None, 1.6):
        np.testing.assert_array_equal(np.asarray(box_histograms(narrow, boxes, n_bins=256, ring=ring)),
                                      np.asarray(box_histograms(wide, boxes, n_bins=256, ring=ring)))
    cells = functools.partial(box_cell_sums, n_bins=256, grid=16, cells=2)
    np.testing.assert_array_equal(np.asarray(jax.vmap(cells, (None, 0))(narrow, boxes)),
                                  np.asarray(jax.vmap(cells, (None, 0))(wide, boxes)))


@pytest.mark.parametrize("color_bins, dtype", [((8, 8, 4), np.uint8), ((16, 16, 4), np.uint16)])
def test_kernel_bin_map_dtype(color_bins, dtype):
    from jaxsal import kernel
    from jaxsal.presets import preset

    frames = textured_image(3, 24, 32)[None]
    config, params = preset("color", n_particles=8, color_bins=color_bins, gradient_bins=4)
    feats = jax.jit(kernel.build(config, (24, 32)).features)(params, frames)
    assert feats.bins.dtype == dtype and feats.orientation.dtype == np.uint8
    want = hsi_bin_indices(rgb_to_hsi(frames[0]), color_bins)
    np.testing.assert_array_equal(np.asarray(feats.bins[0]), np.asarray(want))


# --------------------------------------------------------------------------- derivatives in the box


def bilinear_sums(bin_map, box, offsets, weights, n_seg, seg=None, weight_map=None):
    """NumPy reference (float64) of the smoothed sums whose derivative ``gradient="bilinear"`` is:
    every sample read by bilinear interpolation between the four pixel centres around it,
    each neighbour's bin one-hot, times its weight-map value; neighbours outside the map count 0."""
    height, width = bin_map.shape
    out = np.zeros(n_seg)
    cx, cy, w, h = (float(v) for v in box)
    for s, ((u, v), k) in enumerate(zip(np.asarray(offsets, np.float64), np.asarray(weights, np.float64))):
        qx, qy = cx + w * u - 0.5, cy + h * v - 0.5
        x0, y0 = int(np.floor(qx)), int(np.floor(qy))
        fx, fy = qx - x0, qy - y0
        for dx, dy, b in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
            x, y = x0 + dx, y0 + dy
            if 0 <= x < width and 0 <= y < height:
                m = 1.0 if weight_map is None else float(weight_map[y, x])
                out[(0 if seg is None else int(seg[s])) + int(bin_map[y, x])] += k * b * m
    return out


def _central(f, box, h=1e-4):
    box = np.asarray(box, np.float64)
    cols = []
    for i in range(4):
        e = np.zeros(4)
        e[i] = h
        cols.append((f(box + e) - f(box - e)) / (2 * h))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("box", [[40.3, 30.7, 21.1, 15.4], [3.2, 57.9, 18.6, 12.3]])  # inside; across two borders
def test_bilinear_gradient_is_the_derivative_of_bilinear_reads(natural, box):
    from jaxsal.histogram import box_cell_sums, cell_of, square_samples

    bins = jnp.asarray(natural[:60, :80], jnp.uint8)
    mag = np.asarray(textured_image(5, 60, 80)[..., 0], np.float32) / 255.0
    box = jnp.asarray(box, jnp.float32)
    # box_cell_sums with a weight map (the shape cue's descriptor): values unchanged, derivative = reference's.
    f = functools.partial(box_cell_sums, bins, n_bins=256, grid=12, cells=2, square=True, weight_map=mag)
    hard = np.asarray(f(box))
    np.testing.assert_array_equal(np.asarray(f(box, gradient="bilinear")), hard)
    jr = np.asarray(jax.jacrev(lambda b: f(b, gradient="bilinear"))(box)).reshape(-1, 4)
    off, w = square_samples(12)
    seg = cell_of(off, 2) * 256
    ref = _central(lambda b: bilinear_sums(np.asarray(bins), b, off, w, 4 * 256, seg, mag), np.asarray(box))
    assert np.abs(ref).max() > 0.1
    np.testing.assert_allclose(jr, ref, atol=2e-3 * np.abs(ref).max())
    assert np.abs(np.asarray(jax.jacrev(lambda b: f(b))(box))).max() == 0.0  # "none": floor reads, no derivative
    # The weight map's cotangent is the transpose of the hard reads (the forward pass's), in both modes.
    ct = jnp.asarray(np.random.default_rng(0).random(hard.shape), jnp.float32)
    for mode in ("none", "bilinear"):
        gm = jax.grad(lambda m, mode=mode: jnp.vdot(box_cell_sums(bins, box, n_bins=256, grid=12, cells=2, square=True,
                                                                   weight_map=m, gradient=mode), ct))(jnp.asarray(mag))
        if mode == "none":
            g_none = np.asarray(gm)
        np.testing.assert_allclose(np.asarray(gm), g_none, rtol=1e-6, atol=1e-7)
    assert np.abs(g_none).max() > 0
    # box_histogram (normalised by the in-map kernel mass, which is piecewise constant) and its ring.
    for ring in (None, 1.6):
        g = functools.partial(box_histogram, bins, n_bins=256, grid=12, ring=ring)
        np.testing.assert_array_equal(np.asarray(g(box, gradient="bilinear")), np.asarray(g(box)))
        off, w = grid_samples(12) if ring is None else ring_samples(12, ring)
        cb = np.asarray(box, np.float64)
        xs, ys = np.floor(cb[0] + cb[2] * off[:, 0]), np.floor(cb[1] + cb[3] * off[:, 1])
        total = np.sum(w * ((xs >= 0) & (xs < 80) & (ys >= 0) & (ys < 60)))
        ref = _central(functools.partial(bilinear_sums, np.asarray(bins), offsets=off, weights=w, n_seg=256), cb) / total
        jg = np.asarray(jax.jacrev(functools.partial(g, gradient="bilinear"))(box))
        np.testing.assert_allclose(jg, ref, atol=2e-3 * np.abs(ref).max())


def test_bilinear_gradient_vmaps_and_rejects_unknown_modes(natural):
    bins = jnp.asarray(natural, jnp.uint8)
    boxes = jnp.array([[80.0, 60.0, 50.0, 40.0], [20.5, 30.2, 30.0, 24.0]])
    loss = lambda b: jnp.sum(box_histograms(bins, b, n_bins=256, grid=10, gradient="bilinear") ** 2)  # noqa: E731
    g = jax.jit(jax.grad(loss))(boxes)
    for i in range(2):
        one = jax.grad(lambda b: jnp.sum(box_histogram(bins, b, n_bins=256, grid=10, gradient="bilinear") ** 2))(boxes[i])
        np.testing.assert_allclose(np.asarray(g[i]), np.asarray(one), rtol=1e-5, atol=1e-7)
    assert np.all(np.isfinite(np.asarray(g))) and np.abs(np.asarray(g)).max() > 0
    with pytest.raises(ValueError, match="gradient must be one of"):
        box_histogram(bins, boxes[0], n_bins=256, gradient="linear")


def test_capped_sqrt_values_exact_and_derivative_finite():
    from jaxsal.histogram import SQRT_GRAD_FLOOR, capped_sqrt

    x = jnp.array([0.0, 1e-12, 1e-8, 1e-4, 0.25, 1.0], jnp.float32)
    np.testing.assert_array_equal(np.asarray(capped_sqrt(x)), np.asarray(jnp.sqrt(x)))
    d = np.asarray(jax.vmap(jax.grad(capped_sqrt))(x))
    np.testing.assert_allclose(d[:2], 0.5 / np.sqrt(SQRT_GRAD_FLOOR), rtol=1e-6)  # below the floor: capped
    np.testing.assert_allclose(d[3:], 0.5 / np.sqrt(np.asarray(x[3:])), rtol=1e-6)  # above it: exact
    # A static floor of its own: capped below it, exact above it.
    d4 = np.asarray(jax.vmap(jax.grad(lambda v: capped_sqrt(v, 1e-4)))(x))
    np.testing.assert_allclose(d4[:4], 0.5 / np.sqrt(1e-4), rtol=1e-6)
    np.testing.assert_allclose(d4[4:], d[4:], rtol=1e-6)
    # An empty bin in both histograms: the Bhattacharyya coefficient's gradient is finite (it was NaN).
    p, q = jnp.array([0.0, 0.5, 0.5]), jnp.array([0.0, 0.25, 0.75])
    gp, gq = jax.grad(lambda a, b: bhattacharyya_distance(a, b), argnums=(0, 1))(p, q)
    assert np.all(np.isfinite(np.asarray(gp))) and np.all(np.isfinite(np.asarray(gq)))
