"""A discriminative scale filter (DSST, Danelljan et al., BMVC 2014): the target's size, frame to frame.

The colour and saliency histograms barely change when a box grows or shrinks
around the target, so the particle filter's likelihood does not say which
size is right (the cross-validated ``sigma_scale`` keeps the box nearly
fixed, and the explicit scale search of :func:`jaxsal.appearance.scale_search`
reuses those cues: it drifts). DSST learns a one-dimensional correlation
filter over scales instead:

* ``S`` patches centred on the estimate, of the estimate's size times
  ``step^k`` (``k = -(S - 1)/2 .. (S - 1)/2``), are each resampled to
  ``P x P`` pixels of the frame's intensity and described by the same
  channels as the correlation template (:func:`jaxsal.correlation.patch_channels`:
  intensity and soft gradient orientations; no spatial window, which would
  hide the box's edges, where its size shows), flattened to ``d`` numbers,
  averaged over cells of ``4 x 4`` pixels, each cell's channel vector
  scaled to unit length (as HOG does: the filter compares layouts, not
  gradient energy), and weighted along ``k`` by a Hann window;
* the filter is the ridge-regression solution ``H = A / (B + lambda)`` in
  the Fourier domain of the scale axis, ``A_j = G conj(F_j)`` per feature
  ``j`` and ``B = sum_j |F_j|^2``, for a Gaussian label ``G`` of ``sigma``
  scale steps peaked at ``k = 0``; ``A`` and ``B`` are running averages
  (rate ``rate``), learned at the estimate;
* on a new frame, the response ``IFFT(sum_j A_j Z_j / (B + lambda))`` over
  the ``S`` scales of the new estimate peaks at the size change.

Everything is a pure function of arrays with static shapes.

Example:
    >>> import jax.numpy as jnp
    >>> from jaxsal import scale_filter
    >>> yy, xx = jnp.mgrid[0:96, 0:96]
    >>> img = ((jnp.abs(xx - 48.0) < 12) & (jnp.abs(yy - 48.0) < 10)).astype(jnp.float32)
    >>> box = jnp.array([48.0, 48.0, 24.0, 20.0])
    >>> f = scale_filter.learn(scale_filter.empty(17, 16, 4), img, box, step=1.05, rate=1.0, sigma=1.0, n_orientations=4)
    >>> float(scale_filter.best_scale(f, img, box, step=1.05, reg=1e-2, n_orientations=4))  # the size it learned
    1.0
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from jaxsal.correlation import blend, n_channels, patch_channels, ridge
from jaxsal.histogram import capped_sqrt

__all__ = ["ScaleFilter", "empty", "scale_factors", "scale_features", "learn", "response", "best_scale"]


class ScaleFilter(NamedTuple):
    """The filter's running averages over ``S`` scales and ``d`` features: ``num``
    ``(S // 2 + 1, d)`` complex64 (``A``), ``den`` ``(S // 2 + 1,)`` float32 (``B``),
    ``learned`` ``()`` bool (any frame learned)."""

    num: jax.Array
    den: jax.Array
    learned: jax.Array


CELL = 4  # pixels per side of a feature cell


def _n_scales(model: ScaleFilter) -> int:
    return 2 * (model.den.shape[0] - 1) + 1  # S is odd: rfft keeps S // 2 + 1 frequencies


def _patch_size(model: ScaleFilter, n_orientations: int) -> int:
    return CELL * int(round((model.num.shape[1] // n_channels(n_orientations)) ** 0.5))


def empty(n_scales: int, size: int, n_orientations: int) -> ScaleFilter:
    """A filter that has learned nothing (its best scale is 1)."""
    if size % CELL or size < CELL:
        raise ValueError(f"the patch size must be a positive multiple of {CELL}, got {size}")
    d = n_channels(n_orientations) * (size // CELL) ** 2
    return ScaleFilter(jnp.zeros((n_scales // 2 + 1, d), jnp.complex64), jnp.zeros((n_scales // 2 + 1,), jnp.float32),
                       jnp.zeros((), bool))


def scale_factors(n_scales: int, step: float) -> jax.Array:
    """``(S,)`` factors ``step^k``, ``k = -(S - 1)/2 .. (S - 1)/2`` (``S`` odd: 1 in the middle)."""
    k = jnp.arange(n_scales, dtype=jnp.float32) - (n_scales - 1) / 2
    return jnp.float32(step) ** k


def scale_features(intensity: ArrayLike, box: jax.Array, *, n_scales: int, size: int, step: float,
                   n_orientations: int, valid_hw: ArrayLike | None = None) -> jax.Array:
    """``(S, d)`` features of the ``S`` patches around ``box`` ``(cx, cy, w, h)``, Hann-weighted over scales
    (``valid_hw``: ``intensity``'s valid region, :func:`jaxsal.correlation.patch_channels`)."""
    factors = scale_factors(n_scales, step)
    boxes = jnp.concatenate([jnp.broadcast_to(box[:2], (n_scales, 2)), box[None, 2:] * factors[:, None]], axis=-1)
    img = jnp.asarray(intensity, jnp.float32)
    feats = jax.vmap(lambda b: patch_channels(img, b, size=size, padding=1.0, n_orientations=n_orientations,
                                                  window=False, valid_hw=valid_hw))(boxes)
    c, n = feats.shape[1], size // CELL
    cells = feats.reshape(n_scales, c, n, CELL, n, CELL).mean(axis=(3, 5))  # (S, C, n, n) cell means
    # each cell's channel vector to unit length (HOG's normalisation): layouts, not gradient energy
    # (the norm as capped_sqrt of the sum of squares: jnp.linalg.norm's values, a finite derivative at an empty
    # cell; the floor 1e-12, the clamp's 1e-6 squared, keeps it exact wherever the clamp does not take over)
    cells = cells / jnp.maximum(capped_sqrt(jnp.sum(cells * cells, axis=1, keepdims=True), 1e-12), 1e-6)
    feats = cells.reshape(n_scales, -1)
    hann = jnp.hanning(n_scales + 2)[1:-1].astype(jnp.float32)
    return feats * hann[:, None]


def _label(n_scales: int, sigma: ArrayLike) -> jax.Array:
    """rFFT of a Gaussian over the scale index peaked at the middle scale (``k = 0``)."""
    k = jnp.arange(n_scales, dtype=jnp.float32) - (n_scales - 1) / 2
    s2 = jnp.maximum(jnp.asarray(sigma, jnp.float32), 0.25) ** 2
    return jnp.fft.rfft(jnp.exp(-0.5 * k * k / s2))


def learn(model: ScaleFilter, intensity: ArrayLike, box: jax.Array, *, step: float, rate: ArrayLike, sigma: ArrayLike,
          n_orientations: int, learn: ArrayLike = True, valid_hw: ArrayLike | None = None) -> ScaleFilter:
    """Blend the filter towards the scales around ``box`` (rate 1 on the first learned frame).

    Args:
      model: the current :class:`ScaleFilter` (its shapes fix ``S`` and ``P``).
      intensity: ``(H, W)`` frame intensity.
      box: ``(4,)`` ``(cx, cy, w, h)`` of the target in ``intensity``'s pixels.
      step: ratio between neighbouring scales (static).
      rate: running-average rate. sigma: label width in scale steps.
      learn: whether to learn at all this frame (else the model is returned unchanged).
      valid_hw: ``intensity``'s valid region (:func:`scale_features`).
    """
    n_scales = _n_scales(model)
    size = _patch_size(model, n_orientations)
    x = jnp.fft.rfft(scale_features(intensity, box, n_scales=n_scales, size=size, step=step,
                                    n_orientations=n_orientations, valid_hw=valid_hw), axis=0)
    num = _label(n_scales, sigma)[:, None] * jnp.conj(x)
    den = jnp.sum(jnp.real(x * jnp.conj(x)), axis=1)
    return blend(model, num, den, rate, learn)


def response(model: ScaleFilter, intensity: ArrayLike, box: jax.Array, *, step: float, reg: ArrayLike,
             n_orientations: int, valid_hw: ArrayLike | None = None) -> jax.Array:
    """The ``(S,)`` response over the scales around ``box``; entry ``k`` scores the size ``box * scale_factors[k]``
    (``valid_hw``: ``intensity``'s valid region)."""
    n_scales = _n_scales(model)
    size = _patch_size(model, n_orientations)
    z = jnp.fft.rfft(scale_features(intensity, box, n_scales=n_scales, size=size, step=step,
                                    n_orientations=n_orientations, valid_hw=valid_hw), axis=0)
    r = jnp.fft.irfft(jnp.sum(model.num * z, axis=1) / (model.den + ridge(model.den, reg)), n=n_scales)
    return jnp.where(model.learned, r, 0.0).astype(jnp.float32)


def best_scale(model: ScaleFilter, intensity: ArrayLike, box: jax.Array, *, step: float, reg: ArrayLike,
               n_orientations: int, valid_hw: ArrayLike | None = None) -> jax.Array:
    """The factor of the response's peak (``()``); 1 while nothing is learned or the response is flat
    (``valid_hw``: ``intensity``'s valid region)."""
    n_scales = _n_scales(model)
    r = response(model, intensity, box, step=step, reg=reg, n_orientations=n_orientations, valid_hw=valid_hw)
    k = jnp.arange(n_scales) - (n_scales - 1) // 2
    r = r - 1e-6 * jnp.abs(k).astype(jnp.float32) * jnp.maximum(jnp.max(jnp.abs(r)), 1e-12)  # ties: the smaller change
    best = jnp.argmax(r)
    return jnp.where(model.learned & jnp.isfinite(r[best]), scale_factors(n_scales, step)[best], 1.0)
