"""Phase-only Fourier (PFT) saliency of colour, intensity and motion, and their fusion (eqs. 6-9).

All maps are computed on the frame downsampled by an integer factor ``k`` with
a box (area) filter to a working size whose long side is at most 128 pixels by
default (:func:`working_shape`), so their cost hardly depends on the frame size
and a frame point ``(x, y)`` maps to ``(x / k, y / k)``.

Choices where the paper is loose:

* Eq. 8 as in Guo et al.'s PFT: ``S = g * |IFFT(exp(i phase(FFT(f))))|^2``,
  with ``g`` a Gaussian of standard deviation ``sigma`` working-size pixels
  (default 3), applied separably with weights renormalised at the border (no
  wrap-around), then min-max normalised to ``[0, 1]``. A constant map (no
  structure, e.g. the motion map of the first frame) has no salient point and
  gives the all-zero map; spectral coefficients below ``PHASE_RTOL`` times the
  largest are treated as zero (their phase is round-off).
* Colour saliency ``S_c`` uses the H and S channels jointly as the complex
  chroma map ``S * exp(2 pi i H)`` (hue is an angle, so it is taken on the
  circle, weighted by saturation); its complex FFT's phase gives ``S_c``.
* Intensity saliency ``S_I`` is the PFT of ``I``; motion saliency ``S_M`` is
  the PFT of eq. 6's ``M = |I_t - I_{t-1}|`` (0 on the first frame), with
  ``MOTION_FLOOR`` (half a grey level) subtracted and negatives set to 0: PFT ignores a
  map's scale, so without the floor round-off alone would look like motion.
* Eq. 9: ``S = (w_c S_c + w_I S_I + w_M S_M) / (w_c + w_I + w_M)``: with the
  paper's 1/3 each this is exactly eq. 9, and for any non-negative weights the
  fused map stays in ``[0, 1]`` so that its histogram bins keep their meaning.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from jaxsal.color import rgb_to_hsi, to_float_image

__all__ = [
    "SaliencyMaps",
    "working_factor",
    "working_shape",
    "downsample",
    "pft",
    "motion",
    "saliency_maps",
    "saliency_components",
    "fuse",
    "fused_saliency",
    "fused_saliency_batch",
    "DEFAULT_WEIGHTS",
]

DEFAULT_WEIGHTS = (1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0)


class SaliencyMaps(NamedTuple):
    """The four maps of eqs. 8-9, each ``(..., h, w)`` float32 in ``[0, 1]``."""

    color: jax.Array
    intensity: jax.Array
    motion: jax.Array
    fused: jax.Array


def working_factor(height: int, width: int, long_side: int = 128) -> int:
    """Integer downsampling factor ``k = ceil(max(H, W) / long_side)`` (at least 1)."""
    if height < 1 or width < 1:
        raise ValueError(f"frame must be at least 1x1, got {height}x{width}")
    if long_side < 1:
        raise ValueError(f"long_side must be >= 1, got {long_side}")
    return max(1, -(-max(height, width) // long_side))


def working_shape(height: int, width: int, long_side: int = 128) -> tuple[int, int]:
    """Working-size ``(h, w) = (ceil(H / k), ceil(W / k))`` with ``k`` from :func:`working_factor`.

    The long side is at most ``long_side`` and both axes share one scale ``1/k``:
    a frame point ``(x, y)`` sits at ``(x / k, y / k)`` in the working maps.
    Frames already no larger than ``long_side`` are kept as they are.
    """
    k = working_factor(height, width, long_side)
    return -(-height // k), -(-width // k)


def downsample(frame: ArrayLike, factor: int) -> jax.Array:
    """Area (box-filter) downsampling of an ``(H, W, C)`` image by an integer ``factor``.

    Each output pixel is the mean of a ``factor x factor`` block (an exact
    antialiasing filter for this scale); the bottom and right edges are padded
    by replication up to a multiple of ``factor``. Returns float32 in ``[0, 1]``.
    """
    img = jnp.asarray(frame)
    k = int(factor)
    if k < 1:
        raise ValueError(f"factor must be >= 1, got {factor}")
    if k == 1:
        return to_float_image(img)
    height, width, channels = img.shape
    h, w = -(-height // k), -(-width // k)
    if (h * k, w * k) != (height, width):
        img = jnp.pad(img, ((0, h * k - height), (0, w * k - width), (0, 0)), mode="edge")
    # Two reshape-and-sum reductions: XLA computes each once and only the first
    # reads the frame. (Strided slice sums were fused into every consumer of
    # the result, re-reading the full frame 7 times: 2.8x slower in the
    # saliency batch; a single 6-axis reshape-reduce was slower still.)
    # Integer sums are exact.
    if img.dtype == jnp.uint8:
        acc = jnp.uint16 if k <= 16 else jnp.uint32
        src, scale = img.astype(acc), 1.0 / (255.0 * k * k)
    else:
        acc = jnp.float32
        src, scale = jnp.clip(img.astype(jnp.float32), 0.0, 1.0), 1.0 / (k * k)
    rows = src.reshape(h, k, w * k * channels).sum(axis=1, dtype=acc)
    block = rows.reshape(h, w, k, channels).sum(axis=2, dtype=acc)
    return block.astype(jnp.float32) * jnp.float32(scale)


def _gaussian_matrix(n: int, sigma: jax.Array) -> jax.Array:
    """``(n, n)`` row-normalised Gaussian smoothing matrix (border weights renormalised)."""
    i = jnp.arange(n, dtype=jnp.float32)
    d2 = (i[:, None] - i[None, :]) ** 2
    s2 = jnp.maximum(jnp.asarray(sigma, jnp.float32), 1e-3) ** 2
    g = jnp.exp(-0.5 * d2 / s2)
    return g / jnp.sum(g, axis=1, keepdims=True)


def _smooth(x: jax.Array, sigma: jax.Array) -> jax.Array:
    gy = _gaussian_matrix(x.shape[-2], sigma)
    gx = _gaussian_matrix(x.shape[-1], sigma)
    return gy @ x @ gx.T


# Intensity changes below half a grey level are not motion (see _maps_one).
MOTION_FLOOR = 0.5 / 255.0

# A map whose range is below this fraction of its magnitude is flat up to
# float32 round-off (of the FFTs and the smoothing sums): it gets no saliency.
FLAT_RTOL = 1e-4


def _normalise01(x: jax.Array) -> jax.Array:
    lo = jnp.min(x)
    span = jnp.max(x) - lo
    tiny = FLAT_RTOL * jnp.maximum(jnp.max(jnp.abs(x)), 1e-30)
    ok = span > tiny
    safe = jnp.where(ok, span, 1.0)
    return jnp.where(ok, (x - lo) / safe, 0.0)


# Spectral coefficients below this fraction of the largest are round-off, not
# phase information: a constant map's FFT is its DC term plus ~1e-7 noise whose
# phases would otherwise be amplified into a full-contrast noise "saliency".
PHASE_RTOL = 64 * float(jnp.finfo(jnp.float32).eps)


def _unit_phase(spec: jax.Array) -> jax.Array:
    mag = jnp.abs(spec)
    ok = mag > PHASE_RTOL * jnp.max(mag)
    return jnp.where(ok, spec / jnp.where(ok, mag, 1.0), 0.0)


def pft(feature_map: ArrayLike, sigma: ArrayLike = 3.0) -> jax.Array:
    """Phase-only Fourier saliency of one feature map (eqs. 7-8).

    Args:
      feature_map: ``(h, w)`` real map, or complex (e.g. the chroma map
        ``S exp(2 pi i H)``), any float dtype.
      sigma: standard deviation of the Gaussian smoothing ``g`` in pixels.

    Returns:
      ``(h, w)`` float32 saliency in ``[0, 1]``; all zeros for a constant map.

    Example:
      >>> import jax.numpy as jnp
      >>> from jaxsal.saliency import pft
      >>> f = jnp.zeros((32, 32)).at[10:14, 20:24].set(1.0)
      >>> s = pft(f)
      >>> bool(s[12, 22] > 0.9)
      True
    """
    f = jnp.asarray(feature_map)
    if f.ndim != 2:
        raise ValueError(f"feature_map must be 2-D, got shape {f.shape}")
    if jnp.iscomplexobj(f):
        recon = jnp.fft.ifft2(_unit_phase(jnp.fft.fft2(f.astype(jnp.complex64))))
    else:
        # Real input: the phase spectrum is Hermitian, so the real FFT pair gives
        # the same reconstruction at half the cost.
        f = f.astype(jnp.float32)
        recon = jnp.fft.irfft2(_unit_phase(jnp.fft.rfft2(f)), s=f.shape)
    power = jnp.real(recon * jnp.conj(recon)).astype(jnp.float32)
    return _normalise01(_smooth(power, sigma))


def motion(prev: ArrayLike, cur: ArrayLike) -> jax.Array:
    """Motion feature ``M = |I_t - I_{t-1}|`` (eq. 6) of two intensity maps, float32."""
    prev = jnp.asarray(prev, jnp.float32)
    cur = jnp.asarray(cur, jnp.float32)
    if prev.shape != cur.shape:
        raise ValueError(f"prev and cur must have the same shape, got {prev.shape} and {cur.shape}")
    return jnp.abs(cur - prev)


def _components_one(small_rgb: jax.Array, prev_i: jax.Array, sigma: jax.Array) -> jax.Array:
    """``(3, h, w)`` stack ``(S_c, S_I, S_M)`` of one working-size frame."""
    hsi = rgb_to_hsi(small_rgb)
    chroma = hsi[..., 1] * jnp.exp(2j * jnp.pi * hsi[..., 0])
    s_c = pft(chroma.astype(jnp.complex64), sigma)
    s_i = pft(hsi[..., 2], sigma)
    m = motion(prev_i, hsi[..., 2])
    # Differences below half a grey level are round-off or quantisation, not
    # motion; PFT is scale-invariant and would blow them up to full contrast.
    # Soft thresholding keeps the map continuous in the frames.
    m = jnp.maximum(m - MOTION_FLOOR, 0.0)
    s_m = pft(m, sigma)
    return jnp.stack([s_c, s_i, s_m])


def fuse(components: ArrayLike, weights: ArrayLike = DEFAULT_WEIGHTS) -> jax.Array:
    """Eq. 9 on a ``(..., 3, h, w)`` stack ``(S_c, S_I, S_M)``: ``(..., h, w)`` in ``[0, 1]``.

    Weights are clipped at 0 and divided by their sum (all-zero weights mean
    1/3 each), so a sweep may vary them freely.
    """
    comps = jnp.asarray(components, jnp.float32)
    w = jnp.maximum(jnp.asarray(weights, jnp.float32), 0.0)
    wsum = jnp.sum(w)
    w = jnp.where(wsum > 0, w / jnp.where(wsum > 0, wsum, 1.0), 1.0 / 3.0)
    return jnp.einsum("...khw,k->...hw", comps, w)


def _check_weights(weights) -> jax.Array:
    w = jnp.asarray(weights, jnp.float32)
    if w.shape != (3,):
        raise ValueError(f"weights must be (w_c, w_I, w_M), got shape {w.shape}")
    return w


def saliency_components(frames: jax.Array, prev_intensity: jax.Array | None, sigma: ArrayLike, long_side: int):
    """Traceable core: ``(T, 3, h, w)`` maps ``(S_c, S_I, S_M)`` and the ``(T, h, w)`` intensities.

    For use inside a caller's ``jit`` (the tracker's feature pass); public
    callers want :func:`saliency_maps`, which validates its inputs.
    """
    k = working_factor(frames.shape[1], frames.shape[2], long_side)
    small = jax.vmap(lambda f: downsample(f, k))(frames)
    inten = jnp.mean(small, axis=-1)
    if prev_intensity is None:  # no frame before: the first frame has no motion
        prev_intensity = inten[0]
    prev = jnp.concatenate([prev_intensity[None], inten[:-1]], axis=0)
    comps = jax.vmap(_components_one, in_axes=(0, 0, None))(small, prev, jnp.asarray(sigma, jnp.float32))
    return comps, inten


@functools.partial(jax.jit, static_argnames=("long_side",))
def _batch(frames, prev_intensity, weights, sigma, long_side):
    comps, inten = saliency_components(frames, prev_intensity, sigma, long_side)
    maps = SaliencyMaps(comps[:, 0], comps[:, 1], comps[:, 2], fuse(comps, weights))
    return maps, inten[-1]


def saliency_maps(
    frames: ArrayLike,
    prev_intensity: ArrayLike | None = None,
    *,
    weights: ArrayLike = DEFAULT_WEIGHTS,
    sigma: ArrayLike = 3.0,
    long_side: int = 128,
) -> tuple[SaliencyMaps, jax.Array]:
    """All saliency maps of ``T`` consecutive frames at once (vmapped over frames).

    Motion for frame ``t`` is taken against frame ``t - 1``; for the first
    frame of the batch, against ``prev_intensity`` (the last working-size
    intensity of the previous batch), or against itself (no motion) when it is
    ``None``. Chaining the returned intensity into the next call gives the same
    maps as one call over all frames.

    Args:
      frames: ``(T, H, W, 3)`` RGB frames, ``uint8`` or float in ``[0, 1]``.
      prev_intensity: ``(h, w)`` working-size intensity of the frame before, or ``None``
        (a larger map, e.g. a tracker state's ``prev_intensity`` on its canvas, is cut to
        its top-left ``(h, w)``).
      weights: ``(w_c, w_I, w_M)`` of eq. 9.
      sigma: PFT smoothing in working-size pixels.
      long_side: working size (static).

    Returns:
      ``(maps, last_intensity)``: :class:`SaliencyMaps` of ``(T, h, w)`` arrays and
      the ``(h, w)`` intensity of the last frame.
    """
    frames = jnp.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3:
        raise ValueError(f"frames must have shape (T, H, W, 3), got {frames.shape}")
    if frames.shape[0] < 1:
        raise ValueError("frames must hold at least one frame")
    shape = working_shape(frames.shape[1], frames.shape[2], long_side)
    if prev_intensity is not None:
        prev_intensity = jnp.asarray(prev_intensity, jnp.float32)
        if prev_intensity.ndim == 2 and prev_intensity.shape != shape and all(
                p >= s for p, s in zip(prev_intensity.shape, shape, strict=True)):
            prev_intensity = prev_intensity[: shape[0], : shape[1]]  # a tracker state's map on its canvas
        if prev_intensity.shape != shape:
            raise ValueError(f"prev_intensity must have the working shape {shape}, got {prev_intensity.shape}")
    return _batch(frames, prev_intensity, _check_weights(weights), jnp.asarray(sigma, jnp.float32), long_side)


def fused_saliency_batch(
    frames: ArrayLike,
    prev_intensity: ArrayLike | None = None,
    *,
    weights: ArrayLike = DEFAULT_WEIGHTS,
    sigma: ArrayLike = 3.0,
    long_side: int = 128,
) -> tuple[jax.Array, jax.Array]:
    """Fused saliency (eq. 9) of ``T`` frames: ``((T, h, w) maps, (h, w) last intensity)``.

    See :func:`saliency_maps` for the arguments; this is the form the tracker calls.
    """
    maps, last = saliency_maps(frames, prev_intensity, weights=weights, sigma=sigma, long_side=long_side)
    return maps.fused, last


def fused_saliency(
    frame: ArrayLike,
    prev_frame: ArrayLike | None = None,
    *,
    weights: ArrayLike = DEFAULT_WEIGHTS,
    sigma: ArrayLike = 3.0,
    long_side: int = 128,
) -> jax.Array:
    """Fused saliency map ``S = w_c S_c + w_I S_I + w_M S_M`` (eq. 9) of one frame.

    Args:
      frame: ``(H, W, 3)`` RGB frame, ``uint8`` or float in ``[0, 1]``.
      prev_frame: the frame before (same shape) for the motion feature, or
        ``None`` for no motion (``S_M = 0``).
      weights, sigma, long_side: as in :func:`saliency_maps`.

    Returns:
      ``(h, w)`` float32 map in ``[0, 1]`` at the working size.

    Example:
      >>> import numpy as np
      >>> from jaxsal.saliency import fused_saliency
      >>> frame = np.zeros((96, 128, 3), np.uint8); frame[40:56, 60:76] = (200, 30, 30)
      >>> fused_saliency(frame).shape
      (96, 128)
    """
    frame = jnp.asarray(frame)
    if frame.ndim != 3 or frame.shape[-1] != 3:
        raise ValueError(f"frame must have shape (H, W, 3), got {frame.shape}")
    prev_i = None
    if prev_frame is not None:
        prev_frame = jnp.asarray(prev_frame)
        if prev_frame.shape != frame.shape:
            raise ValueError(f"prev_frame shape {prev_frame.shape} differs from frame shape {frame.shape}")
        k = working_factor(frame.shape[0], frame.shape[1], long_side)
        prev_i = jnp.mean(downsample(prev_frame, k), axis=-1)
    fused, _ = fused_saliency_batch(frame[None], prev_i, weights=weights, sigma=sigma, long_side=long_side)
    return fused[0]
