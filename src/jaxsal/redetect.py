"""Salient-region candidates for re-detection (paper §3 (4)).

"Select the smallest distance from the salience regions to replace a large
number of support vectors": the peaks of the fused saliency map (eq. 9) are
the salient regions; a box of the current target size is put on each, scored
like any particle (eq. 10, the ring factor and the ASVM, whose kernel makes
the score a function of §3 (3)'s feature-space distance to the learned
model), and the candidates replace the weakest particles. This is how the
tracker finds the target again after an occlusion or a jump that its motion
model cannot follow.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jax import lax

__all__ = ["saliency_peaks", "candidate_boxes"]


def _max_filter(s: jax.Array, radius: int) -> jax.Array:
    """The maximum over each pixel's ``(2 radius + 1)^2`` neighbourhood (``-inf`` beyond the edges).

    Separable: the maximum of shifted rows, then of shifted columns, which XLA
    fuses into two elementwise loops; ``lax.reduce_window`` computes the same
    (max is exact) in a scalar loop of ``(2 radius + 1)^2`` reads per pixel,
    0.25 ms for a 72x128 map on XLA:CPU against ~0.01 ms for this.
    """
    height, width = s.shape
    size = 2 * radius + 1
    p = jnp.pad(s, radius, constant_values=-jnp.inf)
    rows = functools.reduce(jnp.maximum, [p[i:i + height, :] for i in range(size)])
    return functools.reduce(jnp.maximum, [rows[:, j:j + width] for j in range(size)])


def saliency_peaks(saliency: jax.Array, k: int, *, radius: int = 2, valid_hw: jax.Array | None = None) -> tuple[jax.Array, jax.Array]:
    """The ``k`` strongest local maxima of a map (non-maximum suppression).

    A pixel is a peak when it is the maximum of its ``(2 radius + 1)^2``
    neighbourhood (ties broken towards the first in raster order by
    ``top_k``); peaks are returned strongest first.

    Args:
      saliency: ``(h, w)`` map.
      k: number of peaks (static); if the map has fewer local maxima the
        remaining entries are the strongest non-peak pixels (value ``-inf``
        in ``values``).
      valid_hw: as :func:`candidate_boxes`' (the map is 0 beyond it).

    Returns:
      ``(xy, values)``: ``(k, 2)`` float32 pixel centres ``(x + 0.5, y + 0.5)``
      in map coordinates and ``(k,)`` their values.
    """
    s = jnp.asarray(saliency, jnp.float32)
    height, width = s.shape
    if valid_hw is not None:  # a map on a canvas: nothing beyond its corner is a peak
        hw = jnp.asarray(valid_hw, jnp.int32)
        inside = (jnp.arange(height)[:, None] < hw[0]) & (jnp.arange(width)[None, :] < hw[1])
        s = jnp.where(inside, s, 0.0)
    local_max = _max_filter(s, radius)
    is_peak = (s >= local_max) & (s > 0)
    scored = jnp.where(is_peak, s, -jnp.inf).reshape(-1)
    k_eff = min(k, height * width)
    values, idx = lax.top_k(scored, k_eff)
    if k_eff < k:  # tiny maps: repeat the best
        values = jnp.concatenate([values, jnp.full((k - k_eff,), -jnp.inf)])
        idx = jnp.concatenate([idx, jnp.broadcast_to(idx[:1], (k - k_eff,))])
    xy = jnp.stack([(idx % width).astype(jnp.float32) + 0.5, (idx // width).astype(jnp.float32) + 0.5], axis=-1)
    return xy, values


def candidate_boxes(saliency: jax.Array, k: int, factor: int, size: jax.Array,
                    valid_hw: jax.Array | None = None) -> tuple[jax.Array, jax.Array]:
    """Boxes ``(k, 4)`` ``(cx, cy, w, h)`` in frame pixels on the ``k`` saliency peaks.

    Args:
      saliency: ``(h, w)`` fused map at the working size.
      k: number of candidates (static).
      factor: working-size downsampling factor (frame pixel = ``factor`` x map pixel; may be traced).
      size: ``(2,)`` width and height to give every candidate (the current estimate's).
      valid_hw: ``(2,)`` ``(h, w)`` of the map's valid top-left region when it lies on a
        larger canvas (:class:`jaxsal.state.Features`); ``None``: the whole map.

    Returns:
      ``(boxes, valid)``: the boxes and a ``(k,)`` mask of real peaks.
    """
    xy, values = saliency_peaks(saliency, k, valid_hw=valid_hw)
    centres = xy * factor
    boxes = jnp.concatenate([centres, jnp.broadcast_to(size, (k, 2))], axis=-1)
    return boxes, jnp.isfinite(values)
