"""A correlation template of the target's gradient structure (a dense shape cue).

Histograms (eqs. 4-5) say *what* a box contains, not *where*: a colour
particle filter's weights are flat over a target-sized neighbourhood, and
its weighted mean drifts. The strongest classical trackers localise with a
discriminative correlation filter (MOSSE, KCF, DSST, Staple, CSR-DCF) on
gradient channels; here one is a cue of the particle filter's likelihood:

* a window of ``padding`` times the target's size, centred on the last
  estimate, is resampled (bilinearly) to ``S x S`` pixels of the frame's
  intensity; its channels are the intensity (mean removed) and ``n``
  unsigned gradient-orientation channels (magnitude split linearly between
  the two nearest orientation bins), smoothed by a 3 x 3 box filter, times
  a cosine window;
* the filter is the multichannel ridge-regression (MOSSE / DCF) solution
  ``H_c = A_c / (B + lambda)`` with ``A_c = Y conj(X_c)`` and
  ``B = sum_c |X_c|^2`` for a Gaussian label ``Y`` of standard deviation
  ``sigma`` window pixels peaked at the window centre; ``A`` and ``B`` are
  running averages (rate ``cf_rate``), learned at the estimate after each frame;
* the response ``r = IFFT(sum_c H_c Z_c)`` over the next frame's window
  (``S x S`` displacements) is read at every particle's centre (bilinear;
  0 outside the window) and enters the log-weights as ``lam_cf r``.

Everything is a pure function of arrays with static shapes; the real FFTs
(``rfft2``) keep the state at ``C x S x (S/2 + 1)`` complex numbers.

Example:
    >>> import jax, jax.numpy as jnp
    >>> from jaxsal import correlation
    >>> img = jnp.zeros((64, 64)).at[28:36, 20:30].set(1.0)
    >>> box = jnp.array([25.0, 32.0, 10.0, 8.0])
    >>> model = correlation.learn(correlation.empty(32, 4), img, box, rate=1.0, padding=2.5, sigma=1.5, n_orientations=4)
    >>> r = correlation.response(model, img, box, padding=2.5, reg=1e-2, n_orientations=4)
    >>> [int(i) for i in jnp.unravel_index(jnp.argmax(r), r.shape)]  # the peak: no displacement
    [0, 0]
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from jaxsal.color import atan2
from jaxsal.histogram import capped_sqrt

__all__ = ["Template", "empty", "window_grid", "patch_channels", "blend", "ridge", "learn", "response", "read_response"]


class Template(NamedTuple):
    """The filter's running averages: ``num`` ``(C, S, S/2 + 1)`` complex64 (``A``),
    ``den`` ``(S, S/2 + 1)`` float32 (``B``), ``learned`` ``()`` bool (any frame learned)."""

    num: jax.Array
    den: jax.Array
    learned: jax.Array


def n_channels(n_orientations: int) -> int:
    """Channels of the template: intensity and ``n_orientations`` gradient channels."""
    return 1 + int(n_orientations)


def empty(size: int, n_orientations: int) -> Template:
    """A template that has learned nothing (its response is 0 everywhere)."""
    c = n_channels(n_orientations)
    return Template(jnp.zeros((c, size, size // 2 + 1), jnp.complex64), jnp.zeros((size, size // 2 + 1), jnp.float32),
                    jnp.zeros((), bool))


def window_grid(box: jax.Array, size: int, padding: float) -> tuple[jax.Array, jax.Array]:
    """Frame coordinates ``(xs (S,), ys (S,))`` of the window's pixel centres: ``padding``
    times the box's width and height, centred on it (0-based continuous pixels)."""
    cx, cy, w, h = box[0], box[1], box[2], box[3]
    t = (jnp.arange(size, dtype=jnp.float32) + 0.5) / size - 0.5
    return cx + padding * w * t, cy + padding * h * t


def _bilinear(img: jax.Array, xs: jax.Array, ys: jax.Array, valid_hw=None) -> jax.Array:
    """``img`` sampled at the grid ``ys x xs`` (pixel centres at ``i + 1/2``), the edges of its valid
    region (``valid_hw``, possibly traced; else the whole image) replicated."""
    height, width = img.shape if valid_hw is None else (valid_hw[0], valid_hw[1])
    x = jnp.clip(xs - 0.5, 0.0, width - 1.0)
    y = jnp.clip(ys - 0.5, 0.0, height - 1.0)
    x0 = jnp.clip(jnp.floor(x).astype(jnp.int32), 0, width - 1)
    y0 = jnp.clip(jnp.floor(y).astype(jnp.int32), 0, height - 1)
    x1 = jnp.minimum(x0 + 1, width - 1)
    y1 = jnp.minimum(y0 + 1, height - 1)
    fx = (x - x0)[None, :]
    fy = (y - y0)[:, None]
    top = img[y0][:, x0] * (1 - fx) + img[y0][:, x1] * fx
    bottom = img[y1][:, x0] * (1 - fx) + img[y1][:, x1] * fx
    return top * (1 - fy) + bottom * fy


def _box3(x: jax.Array) -> jax.Array:
    p = jnp.pad(x, ((0, 0), (1, 1), (1, 1)), mode="edge")
    s = p[:, :-2] + p[:, 1:-1] + p[:, 2:]
    return (s[:, :, :-2] + s[:, :, 1:-1] + s[:, :, 2:]) / 9.0


def patch_channels(intensity: ArrayLike, box: jax.Array, *, size: int, padding: float, n_orientations: int,
                   window: bool = True, valid_hw: ArrayLike | None = None) -> jax.Array:
    """The window's ``(C, S, S)`` channels (intensity, soft gradient orientations), times a cosine
    window (``window=False``: not; the scale filter keeps the box's edges, where its size shows).
    ``valid_hw``: the ``(height, width)`` of ``intensity``'s valid top-left region (a map on a
    canvas, :class:`jaxsal.state.Features`; may be traced), whose edges are replicated beyond it."""
    xs, ys = window_grid(box, size, padding)
    vhw = None if valid_hw is None else jnp.asarray(valid_hw, jnp.int32)
    g = _bilinear(jnp.asarray(intensity, jnp.float32), xs, ys, vhw)
    p = jnp.pad(g, 1, mode="edge")
    gx = 0.5 * (p[1:-1, 2:] - p[1:-1, :-2])
    gy = 0.5 * (p[2:, 1:-1] - p[:-2, 1:-1])
    # sqrt's values; its slope capped at 0, where a flat patch (gx = gy = 0) would give the box's
    # derivative inf * 0 = NaN (jaxsal tune differentiates the template through the box).
    mag = capped_sqrt(gx * gx + gy * gy)
    n = int(n_orientations)
    pos = jnp.mod(atan2(gy, gx), jnp.float32(jnp.pi)) * (n / jnp.pi) - 0.5  # bin centres at k + 1/2
    lo = jnp.floor(pos)
    frac = pos - lo
    k = jnp.arange(n, dtype=jnp.float32)[:, None, None]
    lo_i = jnp.mod(lo, n)[None]
    hi_i = jnp.mod(lo + 1, n)[None]
    ori = mag[None] * ((k == lo_i) * (1 - frac)[None] + (k == hi_i) * frac[None])
    gray = (g - jnp.mean(g))[None]
    chans = _box3(jnp.concatenate([gray, 4.0 * ori], axis=0))
    if not window:
        return chans
    win = jnp.outer(jnp.hanning(size + 2)[1:-1], jnp.hanning(size + 2)[1:-1]).astype(jnp.float32)
    return chans * win[None]


def _label(size: int, sigma: ArrayLike) -> jax.Array:
    """FFT of a Gaussian label peaked at displacement (0, 0) (circularly)."""
    d = jnp.minimum(jnp.arange(size), size - jnp.arange(size)).astype(jnp.float32)
    s2 = jnp.maximum(jnp.asarray(sigma, jnp.float32), 0.25) ** 2
    y = jnp.exp(-0.5 * (d[:, None] ** 2 + d[None, :] ** 2) / s2)
    return jnp.fft.rfft2(y)


def blend(model, num: jax.Array, den: jax.Array, rate: ArrayLike, learn: ArrayLike):
    """A correlation filter's running averages ``(num, den, learned)`` moved towards one frame's
    ``num``, ``den`` by ``rate`` (1 on the first learned frame, 0 when not ``learn``); ``model`` is a
    :class:`Template` or any NamedTuple of those three fields (the scale filter's), returned as its type."""
    r = jnp.where(model.learned, jnp.clip(jnp.asarray(rate, jnp.float32), 0.0, 1.0), 1.0)
    r = jnp.where(jnp.asarray(learn, bool), r, 0.0)
    return type(model)((1 - r) * model.num + r * num.astype(jnp.complex64), (1 - r) * model.den + r * den,
                       model.learned | jnp.asarray(learn, bool))


def ridge(den: jax.Array, reg: ArrayLike) -> jax.Array:
    """The ridge regression's ``lambda``: ``reg`` relative to the filter's mean spectral energy (scale-free)."""
    return jnp.maximum(jnp.asarray(reg, jnp.float32), 1e-6) * jnp.maximum(jnp.mean(den), 1e-12)


def learn(model: Template, intensity: ArrayLike, box: jax.Array, *, rate: ArrayLike, padding: float,
          sigma: ArrayLike, n_orientations: int, learn: ArrayLike = True, valid_hw: ArrayLike | None = None) -> Template:
    """Blend the template towards the window at ``box`` (rate 1 on the first learned frame).

    Args:
      model: the current :class:`Template`.
      intensity: ``(H, W)`` frame intensity.
      box: ``(4,)`` ``(cx, cy, w, h)`` of the target in ``intensity``'s pixels.
      rate: running-average rate. sigma: label width (window pixels).
      learn: whether to learn at all this frame (else the model is returned unchanged).
      valid_hw: ``intensity``'s valid region (:func:`patch_channels`).
    """
    size = model.den.shape[0]
    x = jnp.fft.rfft2(patch_channels(intensity, box, size=size, padding=padding, n_orientations=n_orientations,
                                     valid_hw=valid_hw))
    num = _label(size, sigma)[None] * jnp.conj(x)
    den = jnp.sum(jnp.real(x * jnp.conj(x)), axis=0)
    return blend(model, num, den, rate, learn)


def response(model: Template, intensity: ArrayLike, box: jax.Array, *, padding: float, reg: ArrayLike,
             n_orientations: int, valid_hw: ArrayLike | None = None) -> jax.Array:
    """The ``(S, S)`` response over the window centred on ``box``; entry ``[i, j]`` is the
    score of displacing the target by ``(j, i)`` window pixels (circularly: ``S - 1`` is ``-1``).
    ``valid_hw``: ``intensity``'s valid region (:func:`patch_channels`)."""
    size = model.den.shape[0]
    z = jnp.fft.rfft2(patch_channels(intensity, box, size=size, padding=padding, n_orientations=n_orientations,
                                     valid_hw=valid_hw))
    # ridge regression: sum_c A_c Z_c / (B + lambda)
    r = jnp.fft.irfft2(jnp.sum(model.num * z, axis=0) / (model.den + ridge(model.den, reg)), s=(size, size))
    return jnp.where(model.learned, r, 0.0).astype(jnp.float32)


def read_response(r: jax.Array, box: jax.Array, centres: jax.Array, padding: float) -> jax.Array:
    """The response at each ``(K, 2)`` frame-pixel centre (bilinear; 0 beyond half a window)."""
    size = r.shape[0]
    step = padding * box[2:] / size  # frame pixels per window pixel (x, y)
    # displacement in window pixels; times the reciprocal, written out: XLA rewrites ``x / broadcast(b)``
    # into ``x * broadcast(1 / b)`` in some programs and not in others (a one-device program, not the
    # same block sharded over several), which made sweeps depend on the device count
    d = (centres - box[None, :2]) * (1.0 / jnp.maximum(step[None], 1e-6))
    inside = jnp.all(jnp.abs(d) < size / 2 - 1, axis=-1)
    x, y = jnp.mod(d[:, 0], size), jnp.mod(d[:, 1], size)
    x0, y0 = jnp.floor(x).astype(jnp.int32), jnp.floor(y).astype(jnp.int32)
    fx, fy = x - x0, y - y0
    x1, y1 = (x0 + 1) % size, (y0 + 1) % size
    v = (r[y0, x0] * (1 - fx) * (1 - fy) + r[y0, x1] * fx * (1 - fy) + r[y1, x0] * (1 - fx) * fy + r[y1, x1] * fx * fy)
    return jnp.where(inside, v, 0.0)
