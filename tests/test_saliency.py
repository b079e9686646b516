"""PFT saliency (eqs. 6-9) against a NumPy np.fft reference; batching; degenerate frames."""

import colorsys

import cv2
import jax
import numpy as np
import pytest

from jaxsal.saliency import (
    FLAT_RTOL,
    PHASE_RTOL,
    downsample,
    fused_saliency,
    fused_saliency_batch,
    motion,
    pft,
    saliency_maps,
    working_factor,
    working_shape,
)
from jaxsal.synthetic import textured_image


def np_gauss(n, sigma):
    i = np.arange(n, dtype=np.float64)
    g = np.exp(-0.5 * (i[:, None] - i[None, :]) ** 2 / sigma**2)
    return g / g.sum(1, keepdims=True)


def np_pft(f, sigma=3.0):
    """Guo et al. PFT with NumPy's complex FFT, in float64."""
    spec = np.fft.fft2(f)
    mag = np.abs(spec)
    keep = mag > PHASE_RTOL * mag.max()
    phase = np.where(keep, spec / np.where(keep, mag, 1), 0)
    power = np.abs(np.fft.ifft2(phase)) ** 2
    sm = np_gauss(f.shape[0], sigma) @ power @ np_gauss(f.shape[1], sigma).T
    span = sm.max() - sm.min()
    return (sm - sm.min()) / span if span > FLAT_RTOL * max(abs(sm).max(), 1e-30) else np.zeros_like(sm)


@pytest.mark.parametrize("shape", [(48, 64), (33, 17), (8, 8)])
def test_pft_matches_numpy_real(shape):
    f = np.random.default_rng(0).normal(size=shape).astype(np.float32)
    np.testing.assert_allclose(pft(f), np_pft(f.astype(np.float64)), atol=2e-5)


def test_pft_matches_numpy_complex():
    rng = np.random.default_rng(1)
    f = (rng.normal(size=(30, 40)) + 1j * rng.normal(size=(30, 40))).astype(np.complex64)
    np.testing.assert_allclose(pft(f, 2.0), np_pft(f.astype(np.complex128), 2.0), atol=2e-5)


def test_pft_finds_the_odd_one_out():
    f = np.zeros((64, 64), np.float32)
    f[20:26, 40:46] = 1.0
    s = np.asarray(pft(f))
    peak = np.unravel_index(np.argmax(s), s.shape)
    assert 18 <= peak[0] <= 28 and 38 <= peak[1] <= 48
    assert s.min() == 0.0 and s.max() == pytest.approx(1.0)


@pytest.mark.parametrize("value", [0.0, 0.5, 1.0])
def test_pft_constant_map_is_zero(value):
    s = np.asarray(pft(np.full((16, 12), value, np.float32)))
    np.testing.assert_array_equal(s, np.zeros((16, 12)))


def test_pft_plain_jit_vmap():
    fs = np.random.default_rng(2).normal(size=(3, 20, 24)).astype(np.float32)
    loop = np.stack([np.asarray(pft(f)) for f in fs])
    np.testing.assert_allclose(jax.jit(pft)(fs[0]), loop[0], atol=1e-6)
    np.testing.assert_allclose(jax.vmap(pft)(fs), loop, atol=1e-6)


def test_motion_eq6():
    a = np.random.default_rng(3).uniform(size=(5, 7)).astype(np.float32)
    b = np.random.default_rng(4).uniform(size=(5, 7)).astype(np.float32)
    np.testing.assert_allclose(motion(a, b), np.abs(b - a), atol=0)
    with pytest.raises(ValueError, match="same shape"):
        motion(a, b[:4])


@pytest.mark.parametrize("hw, k, out", [((360, 640), 5, (72, 128)), ((720, 1280), 10, (72, 128)), ((96, 128), 1, (96, 128)),
                                        ((288, 352), 3, (96, 118)), ((1, 1), 1, (1, 1))])
def test_working_shape(hw, k, out):
    assert working_factor(*hw) == k and working_shape(*hw) == out


def test_downsample_matches_opencv_area():
    img = textured_image(0, 60, 80)
    ours = np.asarray(downsample(img, 4))
    ref = cv2.resize(img.astype(np.float32) / 255.0, (20, 15), interpolation=cv2.INTER_AREA)
    np.testing.assert_allclose(ours, ref, atol=1e-6)
    # not a multiple of k: the last block replicates the edge
    odd = np.asarray(downsample(img[:58, :79], 4))
    padded = np.pad(img[:58, :79], ((0, 2), (0, 1), (0, 0)), mode="edge").astype(np.float32) / 255.0
    np.testing.assert_allclose(odd, cv2.resize(padded, (20, 15), interpolation=cv2.INTER_AREA), atol=1e-6)


def np_fused(frame, prev, weights=(1 / 3, 1 / 3, 1 / 3), k=1):
    """Eq. 9 from independent parts: colorsys HSV-free HSI via eq. 3 in NumPy, np.fft PFT."""
    def small(img):
        f = img.astype(np.float64) / 255.0
        h, w = f.shape[0] // k, f.shape[1] // k
        return f[: h * k, : w * k].reshape(h, k, w, k, 3).mean((1, 3))
    cur = small(frame)
    r, g, b = cur[..., 0], cur[..., 1], cur[..., 2]
    i = cur.mean(-1)
    s = np.where(i > 0, 1 - cur.min(-1) / np.where(i > 0, i, 1), 0)
    hue = np.mod(np.arctan2(np.sqrt(3) * (g - b), 2 * r - g - b) / (2 * np.pi), 1.0)
    s_c = np_pft(s * np.exp(2j * np.pi * hue))
    s_i = np_pft(i)
    prev_i = small(prev).mean(-1) if prev is not None else i
    m = np.abs(i - prev_i)
    s_m = np_pft(np.maximum(m - 0.5 / 255, 0.0))
    w = np.asarray(weights) / np.sum(weights)
    return w[0] * s_c + w[1] * s_i + w[2] * s_m


def test_fused_matches_numpy_reference():
    a = textured_image(1, 64, 96)
    b = np.roll(a, 3, axis=1)
    np.testing.assert_allclose(fused_saliency(b, a, long_side=128), np_fused(b, a), atol=5e-5)
    np.testing.assert_allclose(fused_saliency(b, a, long_side=48), np_fused(b, a, k=2), atol=5e-5)
    w = (0.6, 0.3, 0.1)
    np.testing.assert_allclose(fused_saliency(b, a, weights=w), np_fused(b, a, w), atol=5e-5)


def test_first_frame_has_no_motion():
    a = textured_image(2, 40, 50)
    maps, _ = saliency_maps(a[None])
    np.testing.assert_array_equal(maps.motion[0], np.zeros((40, 50)))
    np.testing.assert_allclose(fused_saliency(a), np_fused(a, None), atol=5e-5)


def test_batch_equals_loop_and_chains():
    rng = np.random.default_rng(5)
    base = textured_image(3, 72, 96)
    frames = np.stack([np.roll(base, 2 * t, axis=1) for t in range(6)])
    frames[3] = np.clip(frames[3].astype(int) + rng.integers(-20, 20, frames[3].shape), 0, 255).astype(np.uint8)
    batch, last = fused_saliency_batch(frames, long_side=48)
    loop = [np.asarray(fused_saliency(frames[0], None, long_side=48))]
    loop += [np.asarray(fused_saliency(frames[t], frames[t - 1], long_side=48)) for t in range(1, 6)]
    np.testing.assert_allclose(batch, np.stack(loop), atol=1e-5)
    first, mid = fused_saliency_batch(frames[:4], long_side=48)
    second, last2 = fused_saliency_batch(frames[4:], mid, long_side=48)
    np.testing.assert_allclose(np.concatenate([first, second]), batch, atol=1e-6)
    np.testing.assert_allclose(last2, last, atol=1e-7)


@pytest.mark.parametrize("fill", [0, 255, 77])
@pytest.mark.parametrize("hw", [(1, 1), (2, 3), (7, 5), (40, 30)])
def test_degenerate_frames_finite(fill, hw):
    frame = np.full((*hw, 3), fill, np.uint8)
    maps, last = saliency_maps(np.stack([frame, frame]))
    for m in maps:
        m = np.asarray(m)
        assert np.all(np.isfinite(m)) and m.min() >= 0 and m.max() <= 1
        np.testing.assert_array_equal(m, np.zeros_like(m))  # no structure, no saliency
    assert np.all(np.isfinite(np.asarray(last)))


def test_colour_saliency_sees_a_hue_pop_out():
    """A red patch on a green field of equal intensity: S_c finds it, S_I cannot."""
    r, g, _ = (np.array(colorsys.hsv_to_rgb(h, 0.8, 0.7)) * 255 for h in (0.0, 1 / 3, 0))
    frame = np.empty((64, 64, 3), np.uint8)
    frame[:] = g.round()
    frame[30:36, 10:16] = r.round()
    maps, _ = saliency_maps(frame[None], long_side=64)
    sc = np.asarray(maps.color[0])
    peak = np.unravel_index(np.argmax(sc), sc.shape)
    assert 27 <= peak[0] <= 39 and 7 <= peak[1] <= 19


def test_bad_input():
    with pytest.raises(ValueError, match=r"\(T, H, W, 3\)"):
        saliency_maps(np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(ValueError, match="weights"):
        saliency_maps(np.zeros((1, 4, 4, 3), np.uint8), weights=(1.0, 2.0))
    with pytest.raises(ValueError, match="working shape"):
        saliency_maps(np.zeros((1, 4, 4, 3), np.uint8), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="differs"):
        fused_saliency(np.zeros((4, 4, 3), np.uint8), np.zeros((5, 4, 3), np.uint8))
    with pytest.raises(ValueError, match="2-D"):
        pft(np.zeros((2, 2, 2)))
