"""RGB to HSI conversion and HSI histogram bin indices (paper eq. 3).

Image convention used throughout jaxsal: frames are ``H x W x 3`` arrays in
**RGB** channel order, either ``uint8`` in ``[0, 255]`` or floating point in
``[0, 1]``. OpenCV decodes to BGR; :mod:`jaxsal.datasets` converts to RGB on
load, so arrays passed here must already be RGB. Inside, everything is
``float32`` in ``[0, 1]``.

Choices where the paper is loose:

* Hue is the usual HSI hue ``theta = arccos(...)`` (``2*pi - theta`` when
  ``B > G``), computed equivalently with ``arctan2(sqrt(3)(G - B), 2R - G - B)``
  so that ``G = B`` (and grey pixels) are defined (a vectorised polynomial
  ``arctan2``, accurate to 5e-7 rad, replaces XLA's scalar one on CPU). It is returned as a fraction
  of a turn in ``[0, 1)``; grey pixels (``R = G = B``) get hue 0.
* ``S = 1 - 3 min(R, G, B) / (R + G + B)``, and ``S = 0`` where ``I = 0``.
* Hue is circular, so its bins wrap: bin 0 is centred on red (hue 0), and hues
  just below 1 fall into bin 0 as well.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

__all__ = ["rgb_to_hsi", "hsi_bin_indices", "rgb_bin_indices", "to_float_image", "intensity", "channel_mean", "n_color_bins", "atan2"]

_TWO_PI = 2.0 * jnp.pi


def atan2(y: jax.Array, x: jax.Array) -> jax.Array:
    """Vectorisable float32 ``arctan2`` (Cephes ``atanf`` polynomial after octant reduction).

    XLA's CPU ``atan2`` is scalar code and dominated the cost of a full-frame
    HSI conversion; this one is selects and a degree-9 polynomial, with an
    absolute error below ``5e-7`` rad. ``atan2(0, 0) = 0``.
    """
    ax, ay = jnp.abs(x), jnp.abs(y)
    hi = jnp.maximum(ax, ay)
    lo = jnp.minimum(ax, ay)
    t = lo / jnp.where(hi > 0, hi, 1.0)  # in [0, 1]
    big = t > 0.41421356  # tan(pi/8): reduce further around pi/4
    t = jnp.where(big, (t - 1.0) / (t + 1.0), t)
    z = t * t
    p = ((((8.05374449538e-2 * z - 1.38776856032e-1) * z + 1.99777106478e-1) * z - 3.33329491539e-1) * z) * t + t
    p = jnp.where(big, p + jnp.float32(jnp.pi / 4), p)
    p = jnp.where(ay > ax, jnp.float32(jnp.pi / 2) - p, p)
    p = jnp.where(x < 0, jnp.float32(jnp.pi) - p, p)
    return jnp.where(y < 0, -p, p)


def to_float_image(frame: ArrayLike) -> jax.Array:
    """Convert a ``uint8`` image to ``float32`` in ``[0, 1]``; float input is cast.

    Args:
      frame: ``(..., 3)`` RGB image, ``uint8`` or float in ``[0, 1]``.

    Returns:
      ``float32`` array of the same shape with values in ``[0, 1]``.
    """
    frame = jnp.asarray(frame)
    if frame.dtype == jnp.uint8:
        return frame.astype(jnp.float32) * jnp.float32(1.0 / 255.0)
    if not jnp.issubdtype(frame.dtype, jnp.floating):
        raise TypeError(f"frame must be uint8 or floating point, got {frame.dtype}")
    return jnp.clip(frame.astype(jnp.float32), 0.0, 1.0)


def channel_mean(rgb: ArrayLike) -> jax.Array:
    """``(R + G + B) / 3`` of a float ``(..., 3)`` image, as elementwise adds.

    For full frames: XLA:CPU does not vectorise ``jnp.mean(rgb, axis=-1)``'s
    reduction over a minor axis of 3 (a 640x360 frame took 12.6 ms against
    0.12 ms here). The adds are in the order a standalone ``jnp.mean`` takes
    on XLA:CPU, ``(R + B) + G``, then the division (bit-identical there,
    ``tests/test_color.py``); inside a larger program XLA may round the
    reduction otherwise, so the two agree to round-off (1 ulp), not always bit for bit.
    """
    rgb = jnp.asarray(rgb)
    return ((rgb[..., 0] + rgb[..., 2]) + rgb[..., 1]) / jnp.asarray(3, rgb.dtype)


def intensity(frame: ArrayLike) -> jax.Array:
    """HSI intensity ``I = (R + G + B) / 3`` of an RGB image, ``float32`` in ``[0, 1]``."""
    rgb = to_float_image(frame)
    return jnp.mean(rgb, axis=-1)


def rgb_to_hsi(frame: ArrayLike) -> jax.Array:
    """Convert RGB to HSI (paper eq. 3).

    Args:
      frame: ``(..., 3)`` RGB image (any leading shape, typically ``H x W x 3``),
        ``uint8`` or float in ``[0, 1]``.

    Returns:
      ``float32`` array of the same shape holding ``(H, S, I)``: hue as a fraction
      of a turn in ``[0, 1)``, saturation and intensity in ``[0, 1]``.

    Example:
      >>> import numpy as np
      >>> from jaxsal.color import rgb_to_hsi
      >>> np.asarray(rgb_to_hsi(np.array([[[255, 0, 0]]], np.uint8)))[0, 0].round(3)
      array([0.   , 1.   , 0.333], dtype=float32)
    """
    frame = jnp.asarray(frame)
    if frame.shape[-1:] != (3,):
        raise ValueError(f"frame must have 3 channels in its last axis, got shape {frame.shape}")
    if frame.dtype == jnp.uint8:
        # Integer-valued channels (exact in float32): S = (sum - 3 min) / sum is
        # then correctly rounded, so values on a bin edge (S = 1/2) bin exactly.
        rgb = frame.astype(jnp.float32)
        scale = jnp.float32(1.0 / 255.0)
    else:
        rgb = to_float_image(frame)
        scale = jnp.float32(1.0)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    # arctan2 form of the arccos hue: defined at G = B and on the grey axis.
    theta = atan2(jnp.sqrt(jnp.float32(3.0)) * (g - b), 2.0 * r - g - b)
    h = jnp.mod(theta / _TWO_PI, 1.0)
    h = jnp.where(h >= 1.0, 0.0, h)  # mod of a tiny negative can round to 1.0
    s, i = _saturation_intensity(r, g, b, scale)
    return jnp.stack([h, s, i], axis=-1)


def _saturation_intensity(r: jax.Array, g: jax.Array, b: jax.Array, scale) -> tuple[jax.Array, jax.Array]:
    """HSI ``S`` and ``I`` of float32 channels (``scale``: what maps a channel to ``[0, 1]``)."""
    total = r + g + b
    i = total * (scale / 3.0)
    safe_total = jnp.where(total > 0, total, 1.0)
    # Elementwise minimum, not jnp.min over the channel axis: the reduction kept
    # XLA:CPU from fusing the conversion (the full-frame bin map took 4.4x longer).
    lo = jnp.minimum(jnp.minimum(r, g), b)
    s = jnp.where(total > 0, (total - 3.0 * lo) / safe_total, 0.0)
    return jnp.clip(s, 0.0, 1.0), i


def n_color_bins(bins: tuple[int, int, int] = (8, 8, 4)) -> int:
    """Number of joint HSI histogram bins ``m = n_h * n_s * n_i``."""
    n_h, n_s, n_i = bins
    return n_h * n_s * n_i


def hsi_bin_indices(hsi: ArrayLike, bins: tuple[int, int, int] = (8, 8, 4)) -> jax.Array:
    """Per-pixel joint bin index of an ``n_h x n_s x n_i`` HSI histogram (eq. 4's ``b(x)``).

    Hue bins wrap: hue bin ``k`` covers ``[(k - 1/2) / n_h, (k + 1/2) / n_h)``
    modulo 1, so red (hue near 0 or near 1) lands in bin 0. Saturation and
    intensity bins are uniform on ``[0, 1]`` with 1 in the last bin.

    Args:
      hsi: ``(..., 3)`` output of :func:`rgb_to_hsi`.
      bins: ``(n_h, n_s, n_i)``, static. Default ``(8, 8, 4)``: 256 bins.

    Returns:
      ``int32`` array of shape ``hsi.shape[:-1]`` with values in
      ``[0, n_h * n_s * n_i)``; index ``= (h_bin * n_s + s_bin) * n_i + i_bin``.
    """
    n_h, n_s, n_i = (int(b) for b in bins)
    if min(n_h, n_s, n_i) < 1:
        raise ValueError(f"bins must be positive, got {bins}")
    hsi = jnp.asarray(hsi, jnp.float32)
    hb = jnp.floor(hsi[..., 0] * n_h + 0.5).astype(jnp.int32) % n_h
    return _joint_index(hb, hsi[..., 1], hsi[..., 2], (n_h, n_s, n_i))


def _joint_index(hb: jax.Array, s: jax.Array, i: jax.Array, bins: tuple[int, int, int]) -> jax.Array:
    n_h, n_s, n_i = bins
    sb = jnp.clip(jnp.floor(s * n_s).astype(jnp.int32), 0, n_s - 1)
    ib = jnp.clip(jnp.floor(i * n_i).astype(jnp.int32), 0, n_i - 1)
    return (hb * n_s + sb) * n_i + ib


def _hue_bins_by_comparison(r: jax.Array, g: jax.Array, b: jax.Array, n_h: int) -> jax.Array:
    """Hue bin of :func:`hsi_bin_indices` (``n_h % 4 == 0``) without the hue itself.

    The hue is ``phi = atan2(sqrt(3) y, x)`` with ``x = 2R - G - B``, ``y = G - B``,
    and bin ``m`` is centred on ``2 pi m / n_h``; the bins are symmetric under
    ``y -> -y`` and (``n_h`` even) ``x -> -x``. So fold ``(x, y)`` into the
    first quadrant, count the bin edges ``(k + 1/2) 2 pi / n_h`` below its angle
    by comparing ``sqrt(3) |y|`` with ``tan(edge) |x|``, and unfold. No edge lies
    on a quadrant's border when ``n_h % 4 == 0``, so there are no ties there.
    """
    x = 2.0 * r - g - b
    y = g - b
    ax = jnp.abs(x)
    ay = jnp.sqrt(jnp.float32(3.0)) * jnp.abs(y)
    edges = [math.tan((k + 0.5) * 2.0 * math.pi / n_h) for k in range(n_h // 4)]
    q = sum((ay > jnp.float32(t) * ax).astype(jnp.int32) for t in edges)
    m = jnp.where(x >= 0, q, n_h // 2 - q)
    return jnp.where(y < 0, (n_h - m) % n_h, m)


def rgb_bin_indices(frame: ArrayLike, bins: tuple[int, int, int] = (8, 8, 4)) -> jax.Array:
    """``hsi_bin_indices(rgb_to_hsi(frame), bins)``, the same values, cheaper for ``uint8`` frames.

    For ``uint8`` frames and ``n_h % 4 == 0`` the hue bin is found by comparisons
    (:func:`_hue_bins_by_comparison`) instead of computing the hue with an
    ``arctan2`` and rounding it: about half the time of a full-frame bin map on
    XLA:CPU. Equal on every one of the 2^24 ``uint8`` colours for the default bins and
    on every ``(2R - G - B, G - B)`` pair (which alone sets the hue) for other
    ``n_h`` (``tests/test_color.py``). Other inputs take the general path.

    Args:
      frame: ``(..., 3)`` RGB image, ``uint8`` or float in ``[0, 1]``.
      bins: ``(n_h, n_s, n_i)``, static.

    Returns:
      ``int32`` joint bin indices of shape ``frame.shape[:-1]``.
    """
    frame = jnp.asarray(frame)
    n_h, n_s, n_i = (int(v) for v in bins)
    if min(n_h, n_s, n_i) < 1:
        raise ValueError(f"bins must be positive, got {bins}")
    if frame.dtype != jnp.uint8 or n_h % 4:
        return hsi_bin_indices(rgb_to_hsi(frame), bins)
    if frame.shape[-1:] != (3,):
        raise ValueError(f"frame must have 3 channels in its last axis, got shape {frame.shape}")
    rgb = frame.astype(jnp.float32)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    s, i = _saturation_intensity(r, g, b, jnp.float32(1.0 / 255.0))
    return _joint_index(_hue_bins_by_comparison(r, g, b, n_h), s, i, (n_h, n_s, n_i))
