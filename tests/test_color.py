"""HSI conversion (eq. 3) and bin indices against a per-pixel Python reference."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis.extra.numpy import arrays

from jaxsal.color import atan2, channel_mean, hsi_bin_indices, n_color_bins, rgb_bin_indices, rgb_to_hsi, to_float_image


def ref_hsi(r, g, b):
    """Eq. 3 with the textbook arccos hue, one pixel at a time, in float64."""
    r, g, b = r / 255.0, g / 255.0, b / 255.0
    i = (r + g + b) / 3.0
    s = 0.0 if i == 0 else 1.0 - min(r, g, b) / i
    num = 0.5 * ((r - g) + (r - b))
    den = math.sqrt((r - g) ** 2 + (r - b) * (g - b))
    if den == 0:
        h = 0.0
    else:
        theta = math.acos(max(-1.0, min(1.0, num / den)))
        h = theta if b <= g else 2 * math.pi - theta
    return (h / (2 * math.pi)) % 1.0, s, i


def circ_diff(a, b):
    d = np.abs(a - b) % 1.0
    return np.minimum(d, 1.0 - d)


@pytest.mark.parametrize(
    "rgb, hsi",
    [
        ((255, 0, 0), (0.0, 1.0, 1 / 3)),  # pure red
        ((0, 255, 0), (1 / 3, 1.0, 1 / 3)),  # pure green
        ((0, 0, 255), (2 / 3, 1.0, 1 / 3)),  # pure blue
        ((128, 128, 128), (0.0, 0.0, 128 / 255)),  # grey: hue defined as 0
        ((0, 0, 0), (0.0, 0.0, 0.0)),  # black: S = 0 where I = 0
        ((255, 255, 255), (0.0, 0.0, 1.0)),  # white
        ((200, 50, 50), (0.0, 1 - 150 / 300, 100 / 255)),  # G = B: red hue, no NaN
        ((10, 200, 200), (0.5, 1 - 30 / 410, 410 / 765)),  # G = B on the cyan side
    ],
)
def test_hand_worked_pixels(rgb, hsi):
    out = np.asarray(rgb_to_hsi(np.array([[rgb]], np.uint8)))[0, 0]
    assert np.all(np.isfinite(out))
    np.testing.assert_allclose(circ_diff(out[0], hsi[0]), 0.0, atol=1e-6)
    np.testing.assert_allclose(out[1:], hsi[1:], atol=1e-6)
    assert 0.0 <= out[0] < 1.0


def test_against_per_pixel_reference():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (23, 17, 3), dtype=np.uint8)
    img[0, :5] = img[0, :5, :1]  # grey pixels
    img[1, :5, 2] = img[1, :5, 1]  # G = B
    out = np.asarray(rgb_to_hsi(img))
    ref = np.array([[ref_hsi(*map(float, px)) for px in row] for row in img])
    np.testing.assert_allclose(circ_diff(out[..., 0], ref[..., 0]), 0.0, atol=2e-6)
    np.testing.assert_allclose(out[..., 1:], ref[..., 1:], atol=2e-6)
    assert out.dtype == np.float32 and np.all((out[..., 0] >= 0) & (out[..., 0] < 1))


def test_float_input_equals_uint8_input():
    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (9, 11, 3), dtype=np.uint8)
    np.testing.assert_allclose(rgb_to_hsi(img.astype(np.float32) / 255.0), rgb_to_hsi(img), atol=1e-6)


def test_fast_atan2_matches_numpy():
    rng = np.random.default_rng(2)
    y = rng.normal(size=20000).astype(np.float32) * rng.choice([1e-3, 1.0, 1e3], 20000).astype(np.float32)
    x = rng.normal(size=20000).astype(np.float32)
    extra = np.array([0, 0, 1, -1, 0, 0, 1, -1, 1, -1], np.float32)
    y, x = np.concatenate([y, extra]), np.concatenate([x, extra[::-1]])
    np.testing.assert_allclose(np.asarray(atan2(y, x)), np.arctan2(y.astype(np.float64), x), atol=5e-7)
    assert float(atan2(jnp.float32(0), jnp.float32(0))) == 0.0


def test_plain_jit_vmap_agree():
    rng = np.random.default_rng(3)
    imgs = rng.integers(0, 256, (4, 8, 6, 3), dtype=np.uint8)
    plain = np.stack([np.asarray(rgb_to_hsi(im)) for im in imgs])
    np.testing.assert_allclose(jax.jit(rgb_to_hsi)(imgs[0]), plain[0], atol=1e-7)
    np.testing.assert_allclose(jax.vmap(rgb_to_hsi)(imgs), plain, atol=1e-7)
    bins = jax.vmap(hsi_bin_indices)(jnp.asarray(plain))
    np.testing.assert_array_equal(bins, np.stack([np.asarray(hsi_bin_indices(p)) for p in plain]))


def test_bin_indices_reference_and_hue_wrap():
    rng = np.random.default_rng(4)
    hsi = rng.uniform(0, 1, (50, 3)).astype(np.float32)
    hsi[:3] = [[0.999, 0.5, 0.5], [0.001, 0.5, 0.5], [0.5, 1.0, 1.0]]
    idx = np.asarray(hsi_bin_indices(hsi, (8, 8, 4)))
    for (h, s, i), k in zip(hsi, idx):
        hb = int(math.floor(h * 8 + 0.5)) % 8
        sb, ib = min(int(s * 8), 7), min(int(i * 4), 3)
        assert k == (hb * 8 + sb) * 4 + ib
    assert idx[0] // 32 == idx[1] // 32 == 0  # hue near 1 and near 0 share bin 0
    assert idx.min() >= 0 and idx.max() < n_color_bins()


@settings(max_examples=30, deadline=None)
@given(arrays(np.uint8, (5, 4, 3)))
def test_hsi_ranges_property(img):
    out = np.asarray(rgb_to_hsi(img))
    assert np.all(np.isfinite(out))
    assert np.all((out[..., 0] >= 0) & (out[..., 0] < 1))
    assert np.all((out[..., 1:] >= 0) & (out[..., 1:] <= 1))
    idx = np.asarray(hsi_bin_indices(out))
    assert idx.min() >= 0 and idx.max() < 256


def test_bad_input():
    with pytest.raises(ValueError, match="3 channels"):
        rgb_to_hsi(np.zeros((4, 4, 4), np.uint8))
    with pytest.raises(TypeError, match="uint8 or floating"):
        rgb_to_hsi(np.zeros((4, 4, 3), np.int32))
    with pytest.raises(ValueError, match="positive"):
        hsi_bin_indices(np.zeros((2, 2, 3), np.float32), (0, 8, 4))


def test_saturation_on_a_bin_edge_bins_exactly():
    # S = 1 - 3 * 2 / 12 = 1/2 exactly: the upper bin (4 of 8), not 3 by round-off.
    out = np.asarray(rgb_to_hsi(np.array([[[3, 2, 7]]], np.uint8)))[0, 0]
    assert out[1] == 0.5
    assert (int(hsi_bin_indices(out)) // 4) % 8 == 4


@pytest.mark.parametrize("shape", [(48, 64, 3), (3, 24, 40, 3)])
def test_channel_mean_is_jnp_mean(shape):
    # channel_mean replaces jnp.mean(rgb, axis=-1) for speed; standalone on XLA:CPU it gives the same
    # bits (inside a larger program XLA may round the mean otherwise), and (R + G + B) / 3 to round-off.
    rng = np.random.default_rng(3)
    for x in (rng.random(shape, dtype=np.float32), to_float_image(rng.integers(0, 256, shape, dtype=np.uint8))):
        x = jnp.asarray(x)
        got = np.asarray(jax.jit(channel_mean)(x))
        np.testing.assert_array_equal(got, np.asarray(jax.jit(lambda a: jnp.mean(a, axis=-1))(x)))
        np.testing.assert_allclose(got, np.asarray(x, np.float64).mean(axis=-1), rtol=0, atol=2e-7)


def _general(frame, bins):
    return np.asarray(jax.jit(lambda f: hsi_bin_indices(rgb_to_hsi(f), bins))(frame))


def _direct(frame, bins):
    return np.asarray(jax.jit(lambda f: rgb_bin_indices(f, bins))(frame))


def test_rgb_bin_indices_equal_the_hue_path_on_every_uint8_colour():
    # All 2^24 colours as one 4096 x 4096 image: the comparison-based hue bin (uint8 path) gives
    # exactly the bins of the arctan2 hue for the default (8, 8, 4) and another saturation / intensity split.
    v = np.arange(256, dtype=np.uint8)
    img = np.stack(np.meshgrid(v, v, v, indexing="ij"), -1).reshape(4096, 4096, 3)
    for bins in [(8, 8, 4), (8, 3, 5)]:
        np.testing.assert_array_equal(_direct(img, bins), _general(img, bins))


@pytest.mark.parametrize("n_h", [4, 12, 16, 24])
def test_rgb_bin_indices_hue_for_other_bin_counts(n_h):
    # The hue depends only on (x, y) = (2R - G - B, G - B): one colour for every reachable pair.
    yy, dd = np.meshgrid(np.arange(-255, 256), np.arange(-255, 256), indexing="ij")  # y = G - B, d = R - B
    lo = np.maximum.reduce([np.zeros_like(yy), -yy, -dd])
    hi = np.minimum.reduce([np.full_like(yy, 255), 255 - yy, 255 - dd])
    ok = lo <= hi
    b = lo[ok]
    img = np.stack([b + dd[ok], b + yy[ok], b], -1).astype(np.uint8)[None]
    assert img.shape[1] == 195841
    np.testing.assert_array_equal(_direct(img, (n_h, 1, 1)), _general(img, (n_h, 1, 1)))


def test_rgb_bin_indices_other_inputs_take_the_general_path():
    rng = np.random.default_rng(5)
    img = rng.integers(0, 256, (3, 16, 20, 3), dtype=np.uint8)
    for frame, bins in [(img.astype(np.float32) / 255.0, (8, 8, 4)), (img, (6, 4, 4)), (img, (10, 2, 2))]:
        np.testing.assert_array_equal(_direct(frame, bins), _general(frame, bins))
    assert np.asarray(jax.vmap(rgb_bin_indices)(img)).shape == (3, 16, 20)
    with pytest.raises(ValueError, match="positive"):
        rgb_bin_indices(img, (8, 0, 4))
    with pytest.raises(ValueError, match="3 channels"):
        rgb_bin_indices(np.zeros((4, 4, 4), np.uint8))
