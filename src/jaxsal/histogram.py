"""Kernel-weighted box histograms and the Bhattacharyya measure (paper eqs. 4-5, §4.2).

A box is ``(cx, cy, w, h)`` in the pixel coordinates of the map it is read
from, 0-based and continuous: pixel ``(row j, col i)`` covers
``[i, i + 1) x [j, j + 1)``, so a box with top-left ``(x, y)`` has
``cx = x + w / 2``.

Eq. 5's sum over the box's pixels is replaced by a sum over a fixed ``G x G``
grid of sample points at the centres of a ``G x G`` partition of the box, each
read from the pixel that contains it. The cost is then the same for every box
(whatever its size) and the function vmaps over particles. Each sample carries
the Epanechnikov profile ``k(r) = 1 - r^2`` of eq. 4, with ``r`` the elliptical
distance from the box centre (``r = 1`` on the ellipse inscribed in the box);
samples with ``r >= 1`` have zero weight and are dropped statically.

Samples that fall outside the map contribute nothing (they are not clamped to
the border). A box with no sample inside the map returns the all-zero
histogram: its Bhattacharyya coefficient with any model is 0 and its distance
is 1, the largest possible, so such a box gets the lowest likelihood. Every
other histogram is non-negative and sums to 1.

The same function builds colour histograms (bin map from
:func:`jaxsal.color.hsi_bin_indices`) and the saliency histogram ``H_s`` of
§4.2 (bin map from :func:`saliency_bin_indices`).

**Derivatives in the box.** Reading each sample at ``floor`` of its
coordinates makes a histogram piecewise constant in the box: its derivative
is 0 almost everywhere (``gradient="none"``, the default). For gradient-based
parameter search (:mod:`jaxsal.tune`), ``gradient="bilinear"`` gives the
histogram a custom VJP (reverse mode only: ``jax.grad`` / ``jax.vjp``, not
``jax.jvp``): the values are the same ``floor`` reads, bit for bit,
and the derivative is that of the same sums with every sample read by
bilinear interpolation between the four pixel centres around it (each
neighbour's bin as a one-hot vector, weighted by its bilinear weight): the
rate at which the box's samples move mass from one bin to the next as the box
moves or grows. It is the derivative of a smoothed histogram (a straight-through
estimate), not of this one; the backward pass keeps only the box and costs
four bin reads per sample, and only when differentiated.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

__all__ = [
    "GRADIENTS",
    "grid_samples",
    "ring_samples",
    "square_samples",
    "cell_of",
    "box_histogram",
    "box_cell_sums",
    "box_gradient_histogram",
    "box_histograms",
    "saliency_bin_indices",
    "bhattacharyya",
    "bhattacharyya_distance",
    "capped_sqrt",
    "SQRT_GRAD_FLOOR",
    "SMOOTH_SQRT_GRAD_FLOOR",
]


@functools.cache
def ring_samples(grid: int, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Samples of the elliptical ring around a box, for a background histogram.

    The ``G x G`` grid spans the box enlarged ``scale`` times about its centre;
    the samples kept lie outside the box's inscribed ellipse and inside the
    enlarged box's, each with weight 1.

    Returns:
      ``(offsets, weights)`` as :func:`grid_samples`, offsets in units of the
      (unenlarged) box's width and height, ``|u|, |v| < scale / 2``.
    """
    if grid < 1 or not scale > 1.0:
        raise ValueError(f"ring_samples needs grid >= 1 and scale > 1, got {grid}, {scale}")
    c = ((np.arange(grid, dtype=np.float64) + 0.5) / grid - 0.5) * scale
    u, v = np.meshgrid(c, c, indexing="xy")
    r2 = (2 * u) ** 2 + (2 * v) ** 2
    keep = (r2 >= 1.0) & (r2 < scale**2)
    offsets = np.stack([u[keep], v[keep]], axis=-1).astype(np.float32)
    weights = np.ones(offsets.shape[0], np.float32)
    offsets.setflags(write=False)
    weights.setflags(write=False)
    return offsets, weights


@functools.cache
def grid_samples(grid: int) -> tuple[np.ndarray, np.ndarray]:
    """Sample offsets and Epanechnikov weights of the ``G x G`` box grid (eq. 4).

    Args:
      grid: ``G``, samples per side (static).

    Returns:
      ``(offsets, weights)``: ``offsets`` is ``(K, 2)`` float32 of
      ``(u, v)`` in ``(-1/2, 1/2)``, fractions of the box width and height from
      its centre; ``weights`` is ``(K,)`` float32, ``1 - r^2`` with
      ``r^2 = (2u)^2 + (2v)^2``. Only the ``K <= G^2`` samples with ``r < 1``
      are kept.
    """
    if grid < 1:
        raise ValueError(f"grid must be >= 1, got {grid}")
    c = (np.arange(grid, dtype=np.float64) + 0.5) / grid - 0.5
    u, v = np.meshgrid(c, c, indexing="xy")
    r2 = (2 * u) ** 2 + (2 * v) ** 2
    keep = r2 < 1.0
    offsets = np.stack([u[keep], v[keep]], axis=-1).astype(np.float32)
    weights = (1.0 - r2[keep]).astype(np.float32)
    offsets.setflags(write=False)
    weights.setflags(write=False)
    return offsets, weights


@functools.cache
def square_samples(grid: int) -> tuple[np.ndarray, np.ndarray]:
    """All ``G x G`` sample offsets of a box's partition, each with weight 1 (for
    descriptors with a spatial layout, where the corners count as much as the centre).

    Returns:
      ``(offsets, weights)`` as :func:`grid_samples`, ``G^2`` samples.
    """
    if grid < 1:
        raise ValueError(f"grid must be >= 1, got {grid}")
    c = (np.arange(grid, dtype=np.float64) + 0.5) / grid - 0.5
    u, v = np.meshgrid(c, c, indexing="xy")
    offsets = np.stack([u.ravel(), v.ravel()], axis=-1).astype(np.float32)
    weights = np.ones(offsets.shape[0], np.float32)
    offsets.setflags(write=False)
    weights.setflags(write=False)
    return offsets, weights


def cell_of(offsets: np.ndarray, cells: int) -> np.ndarray:
    """Cell index ``row * cells + col`` of each offset ``(u, v)`` in ``(-1/2, 1/2)`` on a ``cells x cells`` layout."""
    col = np.clip(np.floor((np.asarray(offsets[:, 0], np.float64) + 0.5) * cells), 0, cells - 1)
    row = np.clip(np.floor((np.asarray(offsets[:, 1], np.float64) + 0.5) * cells), 0, cells - 1)
    return (row * cells + col).astype(np.int32)


def saliency_bin_indices(saliency_map: ArrayLike, n_bins: int = 16) -> jax.Array:
    """Bin index of each saliency value in ``[0, 1]`` for ``H_s`` (§4.2), ``int32``.

    Uniform bins on ``[0, 1]``; 1 falls in the last bin; values are clipped.
    """
    if n_bins < 1:
        raise ValueError(f"n_bins must be >= 1, got {n_bins}")
    s = jnp.asarray(saliency_map, jnp.float32)
    return jnp.clip(jnp.floor(s * n_bins).astype(jnp.int32), 0, n_bins - 1)


def _valid(bin_map, valid_hw):
    """``(height, width, stride)``: the map's valid region (``valid_hw``, possibly traced, else its
    whole shape) and its row stride (the map's static width)."""
    stride = bin_map.shape[1]
    if valid_hw is None:
        return bin_map.shape[0], stride, stride
    hw = jnp.asarray(valid_hw, jnp.int32)
    return hw[0], hw[1], stride


def _sample_indices(box: jax.Array, offsets: jax.Array, height, width, stride: int):
    cx, cy, w, h = box[0], box[1], box[2], box[3]
    xs = jnp.floor(cx + w * offsets[:, 0]).astype(jnp.int32)
    ys = jnp.floor(cy + h * offsets[:, 1]).astype(jnp.int32)
    inside = (xs >= 0) & (xs < width) & (ys >= 0) & (ys < height)
    flat = jnp.clip(ys, 0, height - 1) * stride + jnp.clip(xs, 0, width - 1)
    return flat, inside


GRADIENTS = ("none", "bilinear")


def _check_gradient(gradient: str) -> str:
    if gradient not in GRADIENTS:
        raise ValueError(f"gradient must be one of {GRADIENTS}, got {gradient!r}")
    return gradient


def _hard_reads(offsets, seg, bin_map, box, valid_hw=None):
    """Each sample's pixel (flat index), whether it lies in the map's valid region, and its segment ``seg + bin``."""
    height, width, stride = _valid(bin_map, valid_hw)
    flat, inside = _sample_indices(box, jnp.asarray(offsets), height, width, stride)
    idx = bin_map.reshape(-1)[flat].astype(jnp.int32)
    return flat, inside, idx if seg is None else jnp.asarray(seg) + idx


def _hard_sums(offsets, weights, seg, n_seg, bin_map, weight_map, box, valid_hw=None):
    """The per-segment sums of the samples' weights, each sample read at the pixel that contains it.

    A sample outside the map adds its weight to one more segment, ``n_seg``, which is dropped,
    instead of adding 0 where it falls: the kept sums are the same bit for bit (``x + 0 = x``), and
    the scatter's updates are the samples' constant weight table rather than one masked per box,
    which XLA:CPU computed in a fusion of its own that re-derived every sample's position
    (the scan at N = 256: ``fused`` 1.27x, ``color`` 1.49x faster a frame; experiments/results/ab_histogram.md)."""
    flat, inside, idx = _hard_reads(offsets, seg, bin_map, box, valid_hw)
    w = jnp.asarray(weights, jnp.float32)
    if weight_map is not None:
        w = w * jnp.asarray(weight_map, jnp.float32).reshape(-1)[flat]
    idx = jnp.where(inside, idx, n_seg)
    return jax.ops.segment_sum(w, idx, num_segments=n_seg + 1, indices_are_sorted=False)[:n_seg]


def _bilinear_box_cotangent(offsets, weights, seg, bin_map, weight_map, box, valid_hw, ct):
    """The cotangent of ``box`` given the sums' cotangent ``ct``, for sums whose every sample is read
    by bilinear interpolation between the four pixel centres around it (each neighbour's bin one-hot,
    times its ``weight_map`` value; a neighbour outside the map counts 0): per sample,
    ``ct . d(sums)/dx`` is ``k (1 - fy) (ct[b10] - ct[b00]) + k fy (ct[b11] - ct[b01])`` (and alike
    in ``y``), then the chain rule through ``x = cx + w u``, ``y = cy + h v``."""
    height, width, stride = _valid(bin_map, valid_hw)
    u, v = jnp.asarray(offsets[:, 0]), jnp.asarray(offsets[:, 1])
    qx = box[0] + box[2] * u - 0.5  # pixel centres at integer + 0.5
    qy = box[1] + box[3] * v - 0.5
    x0, y0 = jnp.floor(qx), jnp.floor(qy)
    fx, fy = qx - x0, qy - y0
    xs = x0.astype(jnp.int32)[:, None] + jnp.asarray([[0, 1, 0, 1]], jnp.int32)
    ys = y0.astype(jnp.int32)[:, None] + jnp.asarray([[0, 0, 1, 1]], jnp.int32)
    inside = (xs >= 0) & (xs < width) & (ys >= 0) & (ys < height)
    flat = jnp.clip(ys, 0, height - 1) * stride + jnp.clip(xs, 0, width - 1)
    idx = bin_map.reshape(-1)[flat].astype(jnp.int32)
    if seg is not None:
        idx = jnp.asarray(seg)[:, None] + idx
    c = jnp.where(inside, ct[idx], 0.0)  # (K, 4): the cotangent of each neighbour's segment
    if weight_map is not None:
        c = c * jnp.asarray(weight_map, jnp.float32).reshape(-1)[flat]
    k = jnp.asarray(weights)
    gx = k * ((1.0 - fy) * (c[:, 1] - c[:, 0]) + fy * (c[:, 3] - c[:, 2]))
    gy = k * ((1.0 - fx) * (c[:, 2] - c[:, 0]) + fx * (c[:, 3] - c[:, 1]))
    return jnp.stack([jnp.sum(gx), jnp.sum(gy), jnp.sum(gx * u), jnp.sum(gy * v)])


@functools.partial(jax.custom_vjp, nondiff_argnums=(0,))
def _smooth_sums(n_seg, offsets, weights, seg, bin_map, weight_map, box, valid_hw):
    """``_hard_sums`` whose reverse-mode derivative in the box is that of bilinear reads
    (:func:`_bilinear_box_cotangent`; a custom VJP: the forward values are the hard sums, bit for
    bit). ``seg``, ``weight_map`` and ``valid_hw`` may be ``None``; the sample tables and the
    valid size get no cotangent."""
    return _hard_sums(offsets, weights, seg, n_seg, bin_map, weight_map, box, valid_hw)


def _smooth_sums_fwd(n_seg, offsets, weights, seg, bin_map, weight_map, box, valid_hw):
    return _smooth_sums(n_seg, offsets, weights, seg, bin_map, weight_map, box, valid_hw), (
        offsets, weights, seg, bin_map, weight_map, box, valid_hw)


def _smooth_sums_bwd(n_seg, res, ct):
    offsets, weights, seg, bin_map, weight_map, box, valid_hw = res
    d_box = _bilinear_box_cotangent(offsets, weights, seg, bin_map, weight_map, box, valid_hw, ct)
    d_map = None
    if weight_map is not None:  # the weight map's own cotangent: the transpose of the forward pass's hard reads
        flat, inside, idx = _hard_reads(offsets, seg, bin_map, box, valid_hw)
        w = jnp.where(inside, jnp.asarray(weights), 0.0) * ct[idx]
        d_map = jax.ops.segment_sum(w, flat, num_segments=weight_map.size).reshape(weight_map.shape)
    return None, None, None, None, d_map, d_box, None


_smooth_sums.defvjp(_smooth_sums_fwd, _smooth_sums_bwd)


def _sums(bin_map, box, offsets, weights, *, n_seg: int, seg=None, weight_map=None, gradient: str = "none",
          valid_hw=None):
    """Weighted per-segment sample counts of a box (segment = ``seg + bin`` of each sample; a
    sample's weight is its kernel weight, times ``weight_map`` at its pixel where given).
    ``gradient``: their derivative in ``box`` (see :data:`GRADIENTS`); the values are the same.
    ``valid_hw``: the map's valid top-left region (samples beyond it count nothing)."""
    vhw = None if valid_hw is None else jnp.asarray(valid_hw, jnp.int32)
    if _check_gradient(gradient) == "none":
        return _hard_sums(offsets, weights, seg, n_seg, bin_map, weight_map, box, vhw)
    wm = None if weight_map is None else jnp.asarray(weight_map, jnp.float32)
    return _smooth_sums(int(n_seg), offsets, weights, seg, bin_map, wm, box, vhw)


def box_histogram(bin_map: ArrayLike, box: ArrayLike, *, n_bins: int, grid: int = 24, ring: float | None = None,
                  gradient: str = "none", valid_hw: ArrayLike | None = None) -> jax.Array:
    """Epanechnikov-weighted, normalised histogram of one box (eqs. 4-5).

    Args:
      bin_map: ``(H, W)`` integer bin index per pixel, values in ``[0, n_bins)``.
      box: ``(4,)`` ``(cx, cy, w, h)`` in ``bin_map`` pixel coordinates.
      n_bins: number of bins ``m`` (static).
      grid: samples per side ``G`` (static).
      ring: if given (a scale > 1, static), the histogram of the ring around
        the box instead (:func:`ring_samples`, uniform weights): the box's
        immediate background.
      gradient: the histogram's derivative with respect to ``box`` (static):
        ``"none"`` (the samples' pixels are ``floor`` of their coordinates,
        so 0 almost everywhere) or ``"bilinear"`` (the derivative of the
        histogram with each sample read by bilinear interpolation between the
        four pixels around it; see :data:`GRADIENTS`). The values are the same.
      valid_hw: ``(2,)`` ``(height, width)`` of the map's valid top-left region, which may
        be traced (a map laid on a larger canvas, :class:`jaxsal.state.Features`): samples
        beyond it lie outside the map. ``None``: the whole map.

    Returns:
      ``(n_bins,)`` float32 histogram ``q_u``: non-negative, summing to 1, or all
      zeros when no sample of the box lies inside the map. A zero-area box reads
      the single pixel under its centre.

    Example:
      >>> import jax.numpy as jnp
      >>> from jaxsal.histogram import box_histogram
      >>> bins = jnp.zeros((8, 8), jnp.int32).at[:, 4:].set(1)
      >>> box_histogram(bins, jnp.array([4.0, 4.0, 8.0, 8.0]), n_bins=2, grid=8)
      Array([0.5, 0.5], dtype=float32)
    """
    bin_map = jnp.asarray(bin_map)
    if bin_map.ndim != 2:
        raise ValueError(f"bin_map must be 2-D (H, W), got shape {bin_map.shape}")
    box = jnp.asarray(box, jnp.float32)
    if box.shape != (4,):
        raise ValueError(f"box must have shape (4,) = (cx, cy, w, h), got {box.shape}")
    offsets, weights = grid_samples(int(grid)) if ring is None else ring_samples(int(grid), float(ring))
    height, width, stride = _valid(bin_map, valid_hw)
    _, inside = _sample_indices(box, jnp.asarray(offsets), height, width, stride)
    hist = _sums(bin_map, box, offsets, weights, n_seg=int(n_bins), gradient=gradient, valid_hw=valid_hw)
    total = jnp.sum(jnp.where(inside, jnp.asarray(weights), 0.0))
    # double-where safe division: no NaN (nor NaN gradient) for an empty box
    safe_total = jnp.where(total > 0, total, 1.0)
    return jnp.where(total > 0, hist / safe_total, 0.0)


def box_cell_sums(
    bin_map: ArrayLike,
    box: ArrayLike,
    *,
    n_bins: int,
    grid: int,
    cells: int = 1,
    square: bool = False,
    weight_map: ArrayLike | None = None,
    gradient: str = "none",
    valid_hw: ArrayLike | None = None,
) -> jax.Array:
    """Unnormalised per-cell weighted bin counts of one box: ``(cells^2, n_bins)``.

    One scatter-add over the box's samples (the Epanechnikov grid of
    :func:`grid_samples`, or with ``square`` the uniform :func:`square_samples`)
    into ``cell * n_bins + bin``. A sample's weight is its kernel weight times
    ``weight_map`` at its pixel (e.g. a gradient magnitude); samples outside
    the map count nothing.

    Args:
      bin_map: ``(H, W)`` integer bins in ``[0, n_bins)``.
      box: ``(4,)`` ``(cx, cy, w, h)`` in map pixels.
      n_bins, grid, cells, square: static.
      weight_map: optional ``(H, W)`` non-negative per-pixel weights.
      gradient: the derivative in ``box``, as :func:`box_histogram`'s.
      valid_hw: the map's valid region, as :func:`box_histogram`'s.
    """
    bin_map = jnp.asarray(bin_map)
    box = jnp.asarray(box, jnp.float32)
    offsets, weights = square_samples(int(grid)) if square else grid_samples(int(grid))
    seg = cell_of(offsets, int(cells)) * np.int32(n_bins)
    sums = _sums(bin_map, box, offsets, weights, n_seg=int(cells) ** 2 * int(n_bins), seg=seg, weight_map=weight_map,
                 gradient=gradient, valid_hw=valid_hw)
    return sums.reshape(int(cells) ** 2, int(n_bins))


def box_gradient_histogram(orientation_map: ArrayLike, magnitude_map: ArrayLike, box: ArrayLike, *,
                           n_orientations: int, grid: int = 16, cells: int = 4, gradient: str = "none",
                           valid_hw: ArrayLike | None = None) -> jax.Array:
    """A HOG-like descriptor of one box: magnitude-weighted orientation histograms of
    ``cells x cells`` cells, ``(cells^2 * n_orientations,)``, normalised to sum 1 (all
    zeros when the box holds no gradient), so that :func:`bhattacharyya` compares two.

    Args:
      orientation_map: ``(H, W)`` int orientation bins in ``[0, n_orientations)``.
      magnitude_map: ``(H, W)`` gradient magnitudes.
      box: ``(4,)`` ``(cx, cy, w, h)`` in map pixels.
      n_orientations, grid, cells: static; ``grid`` samples per side (uniform weights).
      gradient: the derivative in ``box``, as :func:`box_histogram`'s.
      valid_hw: the maps' valid region, as :func:`box_histogram`'s.

    Example:
      >>> import jax.numpy as jnp
      >>> from jaxsal.histogram import box_gradient_histogram
      >>> ori = jnp.zeros((8, 8), jnp.int32); mag = jnp.ones((8, 8))
      >>> box_gradient_histogram(ori, mag, jnp.array([4.0, 4.0, 8.0, 8.0]), n_orientations=2, grid=4, cells=1)
      Array([1., 0.], dtype=float32)
    """
    sums = box_cell_sums(orientation_map, box, n_bins=n_orientations, grid=grid, cells=cells, square=True,
                         weight_map=jnp.maximum(jnp.asarray(magnitude_map, jnp.float32), 0.0),
                         gradient=gradient, valid_hw=valid_hw).reshape(-1)
    total = jnp.sum(sums)
    safe = jnp.where(total > 0, total, 1.0)
    return jnp.where(total > 0, sums / safe, 0.0)


def box_histograms(bin_map: ArrayLike, boxes: ArrayLike, *, n_bins: int, grid: int = 24, ring: float | None = None,
                   gradient: str = "none", valid_hw: ArrayLike | None = None) -> jax.Array:
    """:func:`box_histogram` vmapped over boxes: ``(N, 4)`` boxes -> ``(N, n_bins)``."""
    boxes = jnp.asarray(boxes, jnp.float32)
    if boxes.ndim != 2 or boxes.shape[-1] != 4:
        raise ValueError(f"boxes must have shape (N, 4), got {boxes.shape}")
    fn = functools.partial(box_histogram, n_bins=n_bins, grid=grid, ring=ring, gradient=gradient, valid_hw=valid_hw)
    return jax.vmap(fn, in_axes=(None, 0))(bin_map, boxes)


SQRT_GRAD_FLOOR = 1e-8
# The floor with bilinear histogram derivatives: about the product of a bin holding one sample's mass of a 24 x 24
# grid's ~450 (~2e-3) and an average bin of 256 (~4e-3), i.e. the histogram's own resolution (see capped_sqrt).
SMOOTH_SQRT_GRAD_FLOOR = 1e-4


@functools.partial(jax.custom_jvp, nondiff_argnums=(1,))
def capped_sqrt(x: ArrayLike, floor: float = SQRT_GRAD_FLOOR) -> jax.Array:
    """``jnp.sqrt(x)`` (the same values) whose derivative is ``0.5 / sqrt(max(x, floor))``:
    finite at 0, where a histogram bin's ``sqrt`` has an infinite slope (a bin that is empty in a
    box or a model, the Bhattacharyya coefficient at 1) that would turn a gradient into ``inf`` or
    ``inf * 0 = NaN``. Above ``floor`` (static; default ``1e-8``) it is the exact derivative.

    With box histograms that carry a derivative (``gradient="bilinear"``), the default floor lets a
    bin that a box's samples barely reach dominate the gradient (a slope of up to 5000 per unit of
    mass, for mass that one sample more or less changes); :data:`SMOOTH_SQRT_GRAD_FLOOR` (``1e-4``,
    the product of one sample's mass and an average bin's) caps it at the histogram's resolution."""
    return jnp.sqrt(x)


@capped_sqrt.defjvp
def _capped_sqrt_jvp(floor, primals, tangents):
    (x,), (dx,) = primals, tangents
    return jnp.sqrt(x), dx * (0.5 / jnp.sqrt(jnp.maximum(x, floor)))


def bhattacharyya(p: ArrayLike, q: ArrayLike, *, grad_floor: float = SQRT_GRAD_FLOOR) -> jax.Array:
    """Bhattacharyya coefficient ``BC = sum_u sqrt(p_u q_u)`` over the last axis, in ``[0, 1]``.

    Negative entries (round-off) are treated as zero; the result is clipped to
    ``[0, 1]``. Broadcasts over leading axes. ``grad_floor``: :func:`capped_sqrt`'s
    (static; it changes the derivative only).
    """
    p = jnp.maximum(jnp.asarray(p, jnp.float32), 0.0)
    q = jnp.maximum(jnp.asarray(q, jnp.float32), 0.0)
    return jnp.clip(jnp.sum(capped_sqrt(p * q, grad_floor), axis=-1), 0.0, 1.0)


def bhattacharyya_distance(p: ArrayLike, q: ArrayLike, *, grad_floor: float = SQRT_GRAD_FLOOR) -> jax.Array:
    """Bhattacharyya distance ``rho = sqrt(1 - BC)`` in ``[0, 1]``; safe when ``BC >= 1`` by round-off."""
    return capped_sqrt(jnp.maximum(1.0 - bhattacharyya(p, q, grad_floor=grad_floor), 0.0), grad_floor)
