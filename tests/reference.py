"""A plain-NumPy reference of the tracker: its frame features and one ``kernel.step``.

Written as a MATLAB implementation of the paper would be, independently of
jaxsal's JAX kernels: NumPy in float32 wherever JAX computes in float32,
``np.arctan2`` (where jaxsal has a polynomial), ``np.fft`` (full complex FFTs
where jaxsal uses real ones for the PFT), ``np.bincount`` for the histograms
and a Python loop over the particles (and over the boxes of every cue). Its
constants are its own copies, so a change of one in ``src`` fails the tests.
It calls nothing of jaxsal except to *obtain inputs*: the random draws
(:func:`step_draws`, :func:`init_draws` reproduce the key splits of
``kernel._step`` / ``kernel._init`` and ``particle.propagate``), so a test
compares deterministic maths. jaxsal's NamedTuples (``TrackerState``,
``Models``, ``Template``) are used only as containers, so the two states
compare leaf by leaf.

Covered: the features (HSI bin map, area downsampling, the colour / intensity /
motion PFT saliency maps, gradient orientation bins and magnitudes, the gray
map), eq. 2 dynamics and the clipping of states, every box cue (the
Epanechnikov colour histogram with or without cells, the saliency histogram,
the background ring, the HOG-like gradient descriptor, the surroundings),
eq. 10 with ``alpha`` (colour / saliency / fused times ``saliency_mix``, one or
two lambdas), the ring term, the discriminative contrast, the gradient cue, the
correlation template (learning at the estimate, the response over the window
around the last estimate read bilinearly at the particles' centres), the
saliency re-detection (§3 (4)), normalisation, the estimate, the confidence,
the model updates, the ESS and systematic resampling; and ``kernel.init``.
Not covered: the ASVM (tested against sklearn / libsvm in ``test_svm*.py``);
:class:`Reference` refuses a config with ``svm_budget > 0``.

Float32 round-off may flip discrete decisions between the two: a histogram
sample on a pixel edge, a resampling index at a CDF boundary, a hue on a bin
edge (``np.arctan2`` vs the polynomial). The reference reports where it is
close to such an edge (``ambiguous`` flags, margins, the CDF) so that a test
can tell a permitted flip from a wrong formula.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from jaxsal.correlation import Template
from jaxsal.state import Models, TrackerState

F32 = np.float32
EPS32 = float(np.finfo(np.float32).eps)

# The reference's own copies of the kernel's constants (src names in brackets).
MOTION_FLOOR = 0.5 / 255.0  # [saliency.MOTION_FLOOR] half a grey level is not motion
FLAT_RTOL = 1e-4  # [saliency.FLAT_RTOL] a map flatter than this has no saliency
PHASE_RTOL = 64 * EPS32  # [saliency.PHASE_RTOL] spectral coefficients below this x max are round-off
CONTRAST_FLOOR = 1e-3  # [appearance.CONTRAST_FLOOR]
MIN_SIZE, MAX_SCALE = 4.0, 1.5  # [particle.clip_states] box sides in [4 px, 1.5 x frame]
CF_LOG_FLOOR = 1e-4  # [kernel._confidence] template response clipped to [1e-4, 1]
PEAK_RADIUS = 2  # [redetect.saliency_peaks] non-maximum suppression radius
# A sample whose coordinate lies within this many float32 ulps of a pixel edge may read either pixel
# (1-ulp differences in exp, FMA contraction, division by the map factor): "ambiguous".
EDGE_ULPS = 6


# =========================================================================== colour (eq. 3)


def to_float(frame: np.ndarray) -> np.ndarray:
    """uint8 -> float32 in [0, 1]; float input clipped."""
    if frame.dtype == np.uint8:
        return frame.astype(F32) * F32(1.0 / 255.0)
    return np.clip(frame.astype(F32), 0.0, 1.0)


def rgb_to_hsi(frame: np.ndarray) -> np.ndarray:
    """``(..., 3)`` RGB -> HSI, hue in turns ``[0, 1)``; ``np.arctan2`` form of the arccos hue."""
    if frame.dtype == np.uint8:  # integer-valued channels: S = (sum - 3 min) / sum correctly rounded
        rgb, scale = frame.astype(F32), F32(1.0 / 255.0)
    else:
        rgb, scale = to_float(frame), F32(1.0)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    total = r + g + b
    i = total * (scale / F32(3.0))
    theta = np.arctan2(F32(math.sqrt(3.0)) * (g - b), F32(2.0) * r - g - b)
    h = np.mod(theta / F32(2.0 * math.pi), F32(1.0))
    h = np.where(h >= 1.0, F32(0.0), h)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(total > 0, (total - F32(3.0) * rgb.min(axis=-1)) / total, F32(0.0))
    return np.stack([h, np.clip(s, 0.0, 1.0), i], axis=-1).astype(F32)


def hsi_bins(hsi: np.ndarray, bins=(8, 8, 4)) -> np.ndarray:
    """Joint bin index ``(h_bin * n_s + s_bin) * n_i + i_bin``; hue bins wrap (bin 0 centred on red)."""
    n_h, n_s, n_i = bins
    hb = np.floor(hsi[..., 0] * F32(n_h) + F32(0.5)).astype(np.int32) % n_h
    sb = np.clip(np.floor(hsi[..., 1] * F32(n_s)).astype(np.int32), 0, n_s - 1)
    ib = np.clip(np.floor(hsi[..., 2] * F32(n_i)).astype(np.int32), 0, n_i - 1)
    return ((hb * n_s + sb) * n_i + ib).astype(np.int32)


def hue_edge_distance(hsi: np.ndarray, n_h: int) -> np.ndarray:
    """Distance (in turns) of each hue from the nearest hue-bin edge ``(k + 1/2) / n_h``: where
    ``np.arctan2`` and jaxsal's polynomial (error < 5e-7 rad) may bin a pixel differently."""
    x = hsi[..., 0].astype(np.float64) * n_h + 0.5
    return np.abs(x - np.round(x)) / n_h


# =========================================================================== saliency (eqs. 6-9)


def working_factor(height: int, width: int, long_side: int) -> int:
    """``k = ceil(max(H, W) / long_side)``, at least 1."""
    return max(1, -(-max(height, width) // long_side))


def downsample(frame: np.ndarray, k: int) -> np.ndarray:
    """Area downsampling by ``k`` (edges replicated to a multiple of ``k``), float32 in [0, 1]."""
    if k == 1:
        return to_float(frame)
    height, width, _ = frame.shape
    h, w = -(-height // k), -(-width // k)
    img = np.pad(frame, ((0, h * k - height), (0, w * k - width), (0, 0)), mode="edge")
    if frame.dtype == np.uint8:
        sums = sum(img[i::k, j::k].astype(np.int64) for i in range(k) for j in range(k))  # exact
        return sums.astype(F32) * F32(1.0 / (255.0 * k * k))
    img = np.clip(img.astype(F32), 0.0, 1.0)
    sums = sum(img[i::k, j::k].astype(np.float64) for i in range(k) for j in range(k))
    return (sums * (1.0 / (k * k))).astype(F32)


def gauss_matrix(n: int, sigma: float) -> np.ndarray:
    """Row-normalised Gaussian smoothing matrix (weights renormalised at the border)."""
    i = np.arange(n, dtype=np.float64)
    g = np.exp(-0.5 * (i[:, None] - i[None, :]) ** 2 / max(float(sigma), 1e-3) ** 2)
    return (g / g.sum(axis=1, keepdims=True)).astype(F32)


def pft(f: np.ndarray, sigma: float) -> np.ndarray:
    """Eq. 8: ``g * |IFFT(exp(i phase(FFT f)))|^2``, min-max normalised; 0 for a flat map.

    Full complex ``np.fft.fft2`` for real and complex maps alike (jaxsal uses ``rfft2`` for real ones).
    """
    spec = np.fft.fft2(f.astype(np.complex64))
    mag = np.abs(spec)
    ok = mag > PHASE_RTOL * mag.max()
    phase = np.where(ok, spec / np.where(ok, mag, 1.0), 0.0).astype(np.complex64)
    recon = np.fft.ifft2(phase)
    power = (recon.real**2 + recon.imag**2).astype(F32)
    sm = gauss_matrix(f.shape[0], sigma) @ power @ gauss_matrix(f.shape[1], sigma).T
    lo, span = sm.min(), sm.max() - sm.min()
    if span > FLAT_RTOL * max(float(np.abs(sm).max()), 1e-30):
        return ((sm - lo) / span).astype(F32)
    return np.zeros_like(sm, dtype=F32)


def saliency_components(frame: np.ndarray, prev_intensity: np.ndarray | None, sigma: float, long_side: int):
    """``(3, h, w)`` maps ``(S_c, S_I, S_M)`` of one frame and its ``(h, w)`` working intensity.

    ``S_c`` is the PFT of the chroma ``S exp(2 pi i H)``, ``S_M`` of ``max(|I_t - I_{t-1}| - floor, 0)``.
    """
    k = working_factor(frame.shape[0], frame.shape[1], long_side)
    small = downsample(frame, k)
    inten = small.mean(axis=-1, dtype=F32)
    prev = inten if prev_intensity is None else np.asarray(prev_intensity, F32)
    hsi = rgb_to_hsi(small)
    chroma = hsi[..., 1].astype(np.float64) * np.exp(2j * np.pi * hsi[..., 0].astype(np.float64))
    m = np.maximum(np.abs(hsi[..., 2] - prev) - F32(MOTION_FLOOR), F32(0.0))
    comps = np.stack([pft(chroma, sigma), pft(hsi[..., 2], sigma), pft(m, sigma)])
    return comps.astype(F32), inten


def frame_intensity(frame: np.ndarray, long_side: int) -> np.ndarray:
    """The working-size intensity (``kernel.intensity``)."""
    k = working_factor(frame.shape[0], frame.shape[1], long_side)
    return downsample(frame, k).mean(axis=-1, dtype=F32)


def fuse(comps: np.ndarray, weights) -> np.ndarray:
    """Eq. 9 with weights clipped at 0 and normalised (all zero: 1/3 each)."""
    w = np.maximum(np.asarray(weights, np.float64), 0.0)
    w = w / w.sum() if w.sum() > 0 else np.full(3, 1.0 / 3.0)
    return sum(F32(w[c]) * comps[c] for c in range(3)).astype(F32)


def saliency_bins(s: np.ndarray, n: int) -> np.ndarray:
    return np.clip(np.floor(s * F32(n)).astype(np.int32), 0, n - 1)


# =========================================================================== gradients


def _central_gradients(f: np.ndarray):
    p = np.pad(f.astype(F32), 1, mode="edge")
    gx = F32(0.5) * (p[1:-1, 2:] - p[1:-1, :-2])
    gy = F32(0.5) * (p[2:, 1:-1] - p[:-2, 1:-1])
    return gx, gy


def orientation_bins(gray: np.ndarray, n: int):
    """Unsigned orientation bins ``floor((atan2(gy, gx) mod pi) n / pi)``, magnitudes, and the angles."""
    gx, gy = _central_gradients(gray)
    mag = np.sqrt(gx * gx + gy * gy)
    theta = np.mod(np.arctan2(gy, gx), F32(math.pi))
    bins = np.clip(np.floor(theta * F32(n / math.pi)).astype(np.int32), 0, n - 1)
    return bins, mag.astype(F32), theta


def orientation_edge_distance(theta: np.ndarray, n: int) -> np.ndarray:
    """Distance (rad) of each angle from the nearest orientation-bin edge ``k pi / n`` (mod pi)."""
    x = theta.astype(np.float64) * n / math.pi
    return np.abs(x - np.round(x)) * math.pi / n


# =========================================================================== frame features


class Features(NamedTuple):
    """One frame's features, field for field ``jaxsal.state.Features`` (NumPy)."""

    bins: np.ndarray
    saliency: np.ndarray
    intensity: np.ndarray
    orientation: np.ndarray | None = None
    magnitude: np.ndarray | None = None
    gray: np.ndarray | None = None


def color_factor(cfg, height: int, width: int) -> int:
    return 1 if cfg.color_long_side <= 0 else working_factor(height, width, cfg.color_long_side)


def color_maps(cfg, frame: np.ndarray):
    """At the colour resolution: the HSI bin map, the gray map, orientation bins and magnitudes
    (``None`` without the shape cue) and the orientations themselves (for edge checks)."""
    frame = np.asarray(frame)
    k = color_factor(cfg, *frame.shape[:2])
    rgb = downsample(frame, k) if k > 1 else frame
    gray = to_float(rgb).mean(axis=-1, dtype=F32)
    ori = mag = theta = None
    if cfg.gradient_bins:
        ori, mag, theta = orientation_bins(gray, cfg.gradient_bins)
    return hsi_bins(rgb_to_hsi(rgb), cfg.color_bins), gray, ori, mag, theta


def frame_features(cfg, prm, frame: np.ndarray, prev_intensity: np.ndarray | None = None) -> Features:
    """``kernel.features`` for one ``(H, W, 3)`` frame (``prev_intensity``: the frame before's, or none)."""
    bins, gray, ori, mag, _ = color_maps(cfg, frame)
    comps, inten = saliency_components(np.asarray(frame), prev_intensity, float(prm.pft_sigma), cfg.long_side)
    return Features(bins, comps, inten, ori, mag, gray if cfg.cf_size else None)


# =========================================================================== box sampling (eqs. 4-5)


def grid_samples(grid: int):
    """``G x G`` sample offsets ``(u, v)`` at the centres of the box's partition inside its
    inscribed ellipse, raster order, with Epanechnikov weights ``1 - r^2``."""
    c = (np.arange(grid) + 0.5) / grid - 0.5
    offs, wts = [], []
    for v in c:
        for u in c:
            r2 = (2 * u) ** 2 + (2 * v) ** 2
            if r2 < 1.0:
                offs.append((u, v))
                wts.append(1.0 - r2)
    return np.array(offs, F32).reshape(-1, 2), np.array(wts, F32)


def ring_samples(grid: int, scale: float):
    """The ring between the box's ellipse and the ``scale`` x box's, weight 1."""
    c = ((np.arange(grid) + 0.5) / grid - 0.5) * scale
    offs = [(u, v) for v in c for u in c if 1.0 <= (2 * u) ** 2 + (2 * v) ** 2 < scale**2]
    return np.array(offs, F32).reshape(-1, 2), np.ones(len(offs), F32)


def square_samples(grid: int):
    c = (np.arange(grid) + 0.5) / grid - 0.5
    offs = [(u, v) for v in c for u in c]
    return np.array(offs, F32), np.ones(len(offs), F32)


def cell_of(offs: np.ndarray, cells: int) -> np.ndarray:
    col = np.clip(np.floor((offs[:, 0].astype(np.float64) + 0.5) * cells), 0, cells - 1)
    row = np.clip(np.floor((offs[:, 1].astype(np.float64) + 0.5) * cells), 0, cells - 1)
    return (row * cells + col).astype(np.int64)


def sample_pixels(box, offs: np.ndarray, height: int, width: int):
    """Pixel of each sample ``floor(c + size * offset)`` (float32), whether it is inside the map,
    and whether it lies within ``EDGE_ULPS`` ulps of a pixel edge (ambiguous under round-off)."""
    cx, cy, w, h = (F32(v) for v in box)
    fx = cx + w * offs[:, 0]
    fy = cy + h * offs[:, 1]
    xs, ys = np.floor(fx).astype(np.int64), np.floor(fy).astype(np.int64)
    inside = (xs >= 0) & (xs < width) & (ys >= 0) & (ys < height)

    def near(f, c, s):
        tol = EDGE_ULPS * np.spacing(F32(abs(c) + abs(s)))
        return np.abs(f.astype(np.float64) - np.round(f.astype(np.float64))) <= tol

    return ys * width + xs, inside, near(fx, cx, w) | near(fy, cy, h)


def cell_sums(bin_map, box, offs, wts, n_bins: int, cells: int = 1, weight_map=None):
    """Unnormalised per-cell weighted bin counts ``(cells^2, n_bins)`` (one ``np.bincount``), and
    whether a sample inside the map could read another pixel (ambiguous)."""
    height, width = bin_map.shape
    flat, inside, near = sample_pixels(box, offs, height, width)
    cell = cell_of(offs, cells)
    if not inside.any():
        return np.zeros((cells * cells, n_bins), F32), bool(near.any())
    f = flat[inside]
    w = wts[inside].astype(np.float64)
    if weight_map is not None:
        w = w * np.maximum(weight_map.reshape(-1)[f], 0.0)
    idx = cell[inside] * n_bins + bin_map.reshape(-1)[f]
    sums = np.bincount(idx, weights=w, minlength=cells * cells * n_bins)
    return sums.reshape(cells * cells, n_bins).astype(F32), bool(near.any())


def normalise_rows(s: np.ndarray) -> np.ndarray:
    tot = s.astype(np.float64).sum(axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(tot > 0, s / np.where(tot > 0, tot, 1.0), 0.0).astype(F32)


def box_hist(bin_map, box, offs, wts, n_bins: int):
    """Normalised histogram of one box (all zeros when no sample is inside), and ambiguity."""
    s, amb = cell_sums(bin_map, box, offs, wts, n_bins)
    return normalise_rows(s)[0], amb


def bc(p, q) -> np.ndarray:
    """Bhattacharyya coefficient over the last axis, in [0, 1]."""
    p = np.maximum(np.asarray(p, np.float64), 0.0)
    q = np.maximum(np.asarray(q, np.float64), 0.0)
    return np.clip(np.sum(np.sqrt(p * q), axis=-1), 0.0, 1.0)


def bdist(p, q) -> np.ndarray:
    return np.sqrt(np.maximum(1.0 - bc(p, q), 0.0))


# =========================================================================== correlation template


def window_grid(box, size: int, padding: float):
    cx, cy, w, h = (F32(v) for v in box)
    t = (np.arange(size, dtype=F32) + F32(0.5)) / F32(size) - F32(0.5)
    return cx + F32(padding) * w * t, cy + F32(padding) * h * t


def bilinear(img: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """``img`` at the grid ``ys x xs`` (pixel centres at ``i + 1/2``), edges replicated, loops over the grid."""
    height, width = img.shape
    out = np.empty((len(ys), len(xs)), np.float64)
    for a, yv in enumerate(ys):
        y = min(max(float(yv) - 0.5, 0.0), height - 1.0)
        y0 = int(math.floor(y))
        y1, fy = min(y0 + 1, height - 1), y - y0
        for b, xv in enumerate(xs):
            x = min(max(float(xv) - 0.5, 0.0), width - 1.0)
            x0 = int(math.floor(x))
            x1, fx = min(x0 + 1, width - 1), x - x0
            top = img[y0, x0] * (1 - fx) + img[y0, x1] * fx
            bottom = img[y1, x0] * (1 - fx) + img[y1, x1] * fx
            out[a, b] = top * (1 - fy) + bottom * fy
    return out.astype(F32)


def _box3(x: np.ndarray) -> np.ndarray:
    p = np.pad(x, ((0, 0), (1, 1), (1, 1)), mode="edge").astype(np.float64)
    out = np.zeros(x.shape, np.float64)
    for dy in range(3):
        for dx in range(3):
            out += p[:, dy:dy + x.shape[1], dx:dx + x.shape[2]]
    return (out / 9.0).astype(F32)


def patch_channels(gray: np.ndarray, box, size: int, padding: float, n_orient: int) -> np.ndarray:
    """``(1 + n, S, S)``: the window's intensity (mean removed) and ``n`` soft orientation channels
    (magnitude split linearly between the two nearest bin centres ``(k + 1/2) pi / n``), 3 x 3 box
    filtered, times a Hann window."""
    xs, ys = window_grid(box, size, padding)
    g = bilinear(np.asarray(gray, F32), xs, ys)
    gx, gy = _central_gradients(g)
    mag = np.sqrt(gx * gx + gy * gy)
    pos = np.mod(np.arctan2(gy, gx), F32(math.pi)) * F32(n_orient / math.pi) - F32(0.5)
    lo = np.floor(pos)
    frac = pos - lo
    ori = np.zeros((n_orient, size, size), F32)
    for i in range(size):
        for j in range(size):
            ori[int(lo[i, j]) % n_orient, i, j] += mag[i, j] * (1 - frac[i, j])
            ori[int(lo[i, j] + 1) % n_orient, i, j] += mag[i, j] * frac[i, j]
    chans = _box3(np.concatenate([(g - g.mean(dtype=np.float64)).astype(F32)[None], F32(4.0) * ori]))
    hann = np.hanning(size + 2)[1:-1]
    return (chans * np.outer(hann, hann).astype(F32)[None]).astype(F32)


def cf_label(size: int, sigma: float) -> np.ndarray:
    """rfft2 of the Gaussian label peaked (circularly) at displacement (0, 0)."""
    d = np.minimum(np.arange(size), size - np.arange(size)).astype(np.float64)
    s2 = max(float(sigma), 0.25) ** 2
    return np.fft.rfft2(np.exp(-0.5 * (d[:, None] ** 2 + d[None, :] ** 2) / s2))


def empty_template(size: int, n_orient: int) -> Template:
    return Template(np.zeros((1 + n_orient, size, size // 2 + 1), np.complex64), np.zeros((size, size // 2 + 1), F32),
                    np.bool_(False))


def cf_learn(t: Template, gray, box, *, rate, padding, sigma, n_orient, learn=True) -> Template:
    """MOSSE / DCF running averages ``A_c = Y conj(X_c)``, ``B = sum_c |X_c|^2`` (rate 1 on the first frame)."""
    size = t.den.shape[0]
    x = np.fft.rfft2(patch_channels(gray, box, size, padding, n_orient).astype(np.float64))
    num = cf_label(size, sigma)[None] * np.conj(x)
    den = np.sum((x * np.conj(x)).real, axis=0)
    r = float(np.clip(rate, 0.0, 1.0)) if bool(t.learned) else 1.0
    r = r if learn else 0.0
    return Template(((1 - r) * t.num + r * num).astype(np.complex64), ((1 - r) * t.den + r * den).astype(F32),
                    np.bool_(bool(t.learned) or bool(learn)))


def cf_response(t: Template, gray, box, *, padding, reg, n_orient) -> np.ndarray:
    """``(S, S)`` response ``IFFT(sum_c A_c Z_c / (B + lambda))``, ``lambda = reg * mean(B)``; 0 unlearned."""
    size = t.den.shape[0]
    if not bool(t.learned):
        return np.zeros((size, size), F32)
    z = np.fft.rfft2(patch_channels(gray, box, size, padding, n_orient).astype(np.float64))
    lam = max(float(reg), 1e-6) * max(float(np.mean(t.den, dtype=np.float64)), 1e-12)
    num = np.sum(t.num.astype(np.complex128) * z, axis=0)
    return np.fft.irfft2(num / (t.den.astype(np.float64) + lam), s=(size, size)).astype(F32)


def cf_read(r: np.ndarray, window, centre, padding: float) -> float:
    """The response at one frame-pixel centre: displacement in window pixels, circular bilinear
    interpolation; 0 beyond ``S / 2 - 1`` window pixels."""
    size = r.shape[0]
    d = [(float(centre[a]) - float(window[a])) / max(padding * float(window[2 + a]) / size, 1e-6) for a in (0, 1)]
    if not all(abs(v) < size / 2 - 1 for v in d):
        return 0.0
    x, y = d[0] % size, d[1] % size
    x0, y0 = int(math.floor(x)) % size, int(math.floor(y)) % size
    fx, fy = x - math.floor(x), y - math.floor(y)
    x1, y1 = (x0 + 1) % size, (y0 + 1) % size
    return float(r[y0, x0] * (1 - fx) * (1 - fy) + r[y0, x1] * fx * (1 - fy)
                 + r[y1, x0] * (1 - fx) * fy + r[y1, x1] * fx * fy)


# =========================================================================== particles (eqs. 2, 10)


def boxes_from_states(x):
    x = np.asarray(x, F32)
    return np.concatenate([x[..., :2], np.exp(x[..., 2:])], axis=-1)


def states_from_boxes(b):
    b = np.asarray(b, F32)
    return np.concatenate([b[..., :2], np.log(b[..., 2:])], axis=-1)


def clip_states(x, height: int, width: int):
    lo = np.array([0.0, 0.0, math.log(MIN_SIZE), math.log(MIN_SIZE)], F32)
    hi = np.array([width, height, math.log(MAX_SCALE * width), math.log(MAX_SCALE * height)], F32)
    fb = np.array([width / 2.0, height / 2.0, math.log(MIN_SIZE), math.log(MIN_SIZE)], F32)
    x = np.where(np.isnan(x), fb[None], np.asarray(x, F32))
    return np.clip(x, lo[None], hi[None]).astype(F32)


class Draws(NamedTuple):
    """The random numbers of a step: eq. 2's standard normals and the resampling uniform."""

    z_pos: np.ndarray  # (N, 2)
    z_scale: np.ndarray  # (N, 1)
    z_aspect: np.ndarray  # (N, 2)
    u0: float


def _normals(key, n: int):
    import jax  # only to obtain the random inputs

    k_pos, k_scale, k_aspect = jax.random.split(key, 3)
    return (np.asarray(jax.random.normal(k_pos, (n, 2))), np.asarray(jax.random.normal(k_scale, (n, 1))),
            np.asarray(jax.random.normal(k_aspect, (n, 2))))


def step_draws(key, n: int) -> Draws:
    """The draws ``kernel.step(key, ...)`` makes: ``k_dyn, k_res = split(key)``, ``propagate``'s
    3-way split of ``k_dyn``, and ``uniform(k_res, ())``."""
    import jax

    k_dyn, k_res = jax.random.split(key)
    return Draws(*_normals(k_dyn, n), float(jax.random.uniform(k_res, ())))


def init_draws(key, n: int) -> Draws:
    """The draws of ``kernel.init(key, ...)`` (``propagate`` on the key itself)."""
    return Draws(*_normals(key, n), float("nan"))


def propagate(x, x_prev, d: Draws, *, sigma_pos, sigma_scale, sigma_aspect, velocity):
    """Eq. 2 (second order): ``X + velocity (X - X_prev) + v``; position noise scales with the box."""
    x, x_prev = np.asarray(x, F32), np.asarray(x_prev, F32)
    size = np.exp(x[:, 2:])
    noise = np.concatenate([d.z_pos * F32(sigma_pos) * size,
                            d.z_scale * F32(sigma_scale) + d.z_aspect * F32(sigma_aspect)], axis=1)
    return (x + F32(velocity) * (x - x_prev) + noise).astype(F32)


def lse(a) -> float:
    a = np.asarray(a, np.float64)
    m = np.max(a)
    if not np.isfinite(m):
        return float(m)
    return float(m + np.log(np.sum(np.exp(a - m))))


def likelihood(rho_c, rho_s, alpha, lam, lam_s):
    """Log of eq. 10, ``log[(1 - a) exp(-lam rho_c^2) + a exp(-lam_s rho_s^2)]``."""
    a = float(np.clip(alpha, 0.0, 1.0))
    log_a = math.log(a) if a > 0 else -np.inf
    log_1a = math.log(1.0 - a) if a < 1 else -np.inf
    rho_c, rho_s = np.asarray(rho_c, np.float64), np.asarray(rho_s, np.float64)
    return np.logaddexp(log_1a - lam * rho_c**2, log_a - lam_s * rho_s**2)


def normalise(lw):
    lw = np.where(np.isnan(lw), -np.inf, np.asarray(lw, np.float64))
    s = lse(lw)
    return lw - s if np.isfinite(s) else np.full(lw.shape, -math.log(lw.shape[0]))


def ess(lw) -> float:
    return math.exp(2.0 * lse(lw) - lse(2.0 * np.asarray(lw, np.float64)))


def systematic_resample(lw, u0: float):
    """Ancestor indices for normalised log-weights, the normalised CDF and the points ``(u0 + i) / N``."""
    n = len(lw)
    cdf = np.cumsum(np.exp(np.asarray(lw, np.float64)))
    cdf = cdf / cdf[-1]
    u = (u0 + np.arange(n)) / n
    return np.clip(np.searchsorted(cdf, u, side="right"), 0, n - 1), cdf, u


def estimate(x, lw):
    """Weighted mean state, position arithmetic and size geometric; the ``(cx, cy, w, h)`` box."""
    w = np.exp(np.asarray(lw, np.float64))
    mean = (w[:, None] * np.asarray(x, np.float64)).sum(axis=0) / max(w.sum(), 1e-30)
    return boxes_from_states(mean.astype(F32))


def xywh_to_cxcywh(b):
    b = np.asarray(b, F32)
    return np.array([b[0] - 1 + b[2] / 2, b[1] - 1 + b[3] / 2, b[2], b[3]], F32)


def cxcywh_to_xywh(b):
    b = np.asarray(b, F32)
    return np.array([b[0] + 1 - b[2] / 2, b[1] + 1 - b[3] / 2, b[2], b[3]], F32)


# =========================================================================== the tracker


class Maps(NamedTuple):
    color_bins: np.ndarray
    saliency_bins: np.ndarray
    saliency: np.ndarray
    orientation: np.ndarray | None
    magnitude: np.ndarray | None
    gray: np.ndarray | None


class BoxFeatures(NamedTuple):
    """Per-box cues (``K`` boxes) and whether any of a box's samples sits on a pixel edge."""

    color: np.ndarray
    cells: np.ndarray | None
    saliency: np.ndarray
    ring: np.ndarray | None
    gradient: np.ndarray | None
    ambiguous: np.ndarray


class Scores(NamedTuple):
    loglik: np.ndarray
    rho_color: np.ndarray
    rho_saliency: np.ndarray
    rho_gradient: np.ndarray
    contrast: np.ndarray
    cf_response: np.ndarray
    features: BoxFeatures


class StepResult(NamedTuple):
    """``state`` and ``info`` (dict of ``Info``'s fields) as ``kernel.step`` returns them, and ``extra``:
    the per-particle and intermediate values a test needs to judge a flip."""

    state: TrackerState
    info: dict
    extra: dict


def _np(a):
    return None if a is None else np.asarray(a)


def _models_np(m) -> Models:
    t = m.template
    if t is not None:
        t = Template(np.asarray(t.num), np.asarray(t.den), np.asarray(t.learned))
    return Models(*(_np(a) for a in m[:5]), t)


class Reference:
    """The tracker of ``(cfg, prm)`` for ``(H, W)`` frames in plain NumPy (no ASVM)."""

    def __init__(self, cfg, prm, frame_hw):
        if cfg.svm_budget:
            raise NotImplementedError("the reference has no ASVM (svm_budget must be 0)")
        self.cfg = cfg
        self.p = type(prm)(*(float(np.asarray(v)) for v in prm))
        self.hw = (int(frame_hw[0]), int(frame_hw[1]))
        self.kc = color_factor(cfg, *self.hw)
        self.ks = working_factor(*self.hw, cfg.long_side)
        self.s_color = grid_samples(cfg.grid)
        self.s_sal = grid_samples(cfg.saliency_grid)
        self.s_ring = ring_samples(cfg.grid, cfg.ring) if cfg.ring else None
        self.s_surround = ring_samples(cfg.grid, cfg.surround) if cfg.surround else None
        self.s_grad = square_samples(cfg.gradient_grid) if cfg.gradient_bins else None

    # ------------------------------------------------------------------ per frame, per box
    def maps(self, f) -> Maps:
        p = self.p
        fused = fuse(np.asarray(f.saliency, F32), (p.w_color, p.w_intensity, p.w_motion))
        return Maps(np.asarray(f.bins), saliency_bins(fused, self.cfg.saliency_bins), fused, _np(f.orientation),
                    _np(f.magnitude), _np(f.gray))

    def box_features(self, maps: Maps, boxes) -> BoxFeatures:
        """Every cue of every box, a Python loop over the boxes."""
        cfg = self.cfg
        boxes = np.asarray(boxes, F32).reshape(-1, 4)
        out = {k: [] for k in ("color", "cells", "saliency", "ring", "gradient", "ambiguous")}
        for box in boxes:
            cb, sb = box / F32(self.kc), box / F32(self.ks)
            sums, a1 = cell_sums(maps.color_bins, cb, *self.s_color, cfg.n_color, cfg.color_cells)
            out["color"].append(normalise_rows(sums.sum(axis=0, dtype=np.float64)[None])[0])
            out["cells"].append(normalise_rows(sums))
            sal, a2 = box_hist(maps.saliency_bins, sb, *self.s_sal, cfg.saliency_bins)
            out["saliency"].append(sal)
            amb = a1 or a2
            if cfg.ring:
                ring, a3 = box_hist(maps.color_bins, cb, *self.s_ring, cfg.n_color)
                out["ring"].append(ring)
                amb = amb or a3
            if cfg.gradient_bins:
                g, a4 = cell_sums(maps.orientation, cb, *self.s_grad, cfg.gradient_bins, cfg.gradient_cells,
                                  weight_map=maps.magnitude)
                out["gradient"].append(normalise_rows(g.reshape(1, -1))[0])
                amb = amb or a4
            out["ambiguous"].append(amb)
        return BoxFeatures(
            np.stack(out["color"]), np.stack(out["cells"]) if cfg.color_cells > 1 else None, np.stack(out["saliency"]),
            np.stack(out["ring"]) if cfg.ring else None, np.stack(out["gradient"]) if cfg.gradient_bins else None,
            np.array(out["ambiguous"]))

    def surroundings(self, maps: Maps, box):
        """Colour histogram of the region between ``box`` and ``surround x box`` (the background's sample)."""
        return box_hist(maps.color_bins, np.asarray(box, F32) / F32(self.kc), *self.s_surround, self.cfg.n_color)

    def alpha(self, rho_c, rho_s) -> float:
        if self.cfg.likelihood == "color":
            return 0.0
        if self.cfg.likelihood == "saliency":
            return 1.0
        mc, ms = float(np.mean(rho_c)), float(np.mean(rho_s))
        a = mc / (mc + ms) if mc + ms > 0 else 0.5
        return float(np.clip(self.p.saliency_mix, 0.0, 1.0)) * a

    def lam_s(self) -> float:
        return self.p.lam if self.cfg.single_lambda else self.p.lam_saliency

    def score(self, maps: Maps, boxes, models: Models, alpha=None, cf=None):
        """Every cue's term of each box's log-likelihood; ``alpha`` from these boxes when ``None``."""
        p, cfg = self.p, self.cfg
        bf = self.box_features(maps, boxes)
        k = len(bf.color)
        if bf.cells is None:
            rho_c = np.array([bdist(bf.color[i], models.color) for i in range(k)])
        else:
            rho_c = np.array([math.sqrt(max(1.0 - float(np.mean(bc(bf.cells[i], models.cells))), 0.0)) for i in range(k)])
        rho_s = np.array([bdist(bf.saliency[i], models.saliency) for i in range(k)])
        if alpha is None:
            alpha = self.alpha(rho_c, rho_s)
        ll = likelihood(rho_c, rho_s, alpha, p.lam, self.lam_s())
        zeros = np.zeros(k)
        if bf.ring is not None:
            ll = ll - p.lam_ring * np.array([bc(bf.ring[i], models.color) for i in range(k)])
        con = zeros
        if models.background is not None:
            prob = models.color.astype(np.float64) / (models.color + models.background + CONTRAST_FLOOR)
            con = np.array([bf.color[i] @ prob - (0.0 if bf.ring is None else bf.ring[i] @ prob) for i in range(k)])
            ll = ll + p.lam_contrast * con
        rho_g = zeros
        if bf.gradient is not None:
            rho_g = np.array([bdist(bf.gradient[i], models.gradient) for i in range(k)])
            ll = ll - p.lam_gradient * rho_g**2
        r = zeros
        if cf is not None:
            resp, window = cf
            r = np.array([cf_read(resp, window, b[:2] / F32(self.kc), cfg.cf_padding) for b in np.asarray(boxes, F32)])
            ll = ll + p.lam_cf * r
        return Scores(ll, rho_c, rho_s, rho_g, con, r, bf), alpha

    def _learn(self, maps, template, box, learn):
        p, cfg = self.p, self.cfg
        return cf_learn(template, maps.gray, np.asarray(box, F32) / F32(self.kc), rate=p.cf_rate,
                        padding=cfg.cf_padding, sigma=p.cf_sigma, n_orient=cfg.cf_orientations, learn=learn)

    # ------------------------------------------------------------------ init and step
    def init_models(self, f, box_c) -> Models:
        maps = self.maps(f)
        bf = self.box_features(maps, np.asarray(box_c, F32)[None])
        bg = self.surroundings(maps, box_c)[0] if self.cfg.surround else None
        t = None
        if self.cfg.cf_size:
            t = self._learn(maps, empty_template(self.cfg.cf_size, self.cfg.cf_orientations), box_c, True)
        return Models(bf.color[0], bf.saliency[0], None if bf.cells is None else bf.cells[0], bg,
                      None if bf.gradient is None else bf.gradient[0], t)

    def init(self, f, box_xywh, draws: Draws) -> TrackerState:
        """``kernel.init``: models on the OTB box, particles spread around it."""
        p, n = self.p, self.cfg.n_particles
        box_c = xywh_to_cxcywh(box_xywh)
        x0 = np.broadcast_to(states_from_boxes(box_c), (n, 4))
        s = p.init_spread
        x = propagate(x0, x0, draws, sigma_pos=p.sigma_pos * s, sigma_scale=p.sigma_scale * s,
                      sigma_aspect=p.sigma_aspect * s, velocity=0.0)
        x = clip_states(x, *self.hw)
        return TrackerState(x, x, np.full(n, -math.log(n), F32), self.init_models(f, box_c), box_c,
                            np.asarray(f.intensity), F32(1.0), None, np.int32(0))

    def _redetect(self, maps, state, models, x, x_prev, log_w, alpha, cf):
        """§3 (4): boxes on the saliency peaks replace the weakest particles when they beat them and the best."""
        p, cfg, n = self.p, self.cfg, self.cfg.n_particles
        k = cfg.redetect_candidates
        s = maps.saliency
        h, w = s.shape
        pad = np.pad(s.astype(np.float64), PEAK_RADIUS, constant_values=-np.inf)
        local_max = np.lib.stride_tricks.sliding_window_view(pad, (2 * PEAK_RADIUS + 1,) * 2).max(axis=(-2, -1))
        peak = (s >= local_max) & (s > 0)  # the maximum of its neighbourhood
        scored = np.where(peak, s, -np.inf).reshape(-1)
        order = np.argsort(-scored, kind="stable")[:min(k, h * w)]  # strongest first, ties by raster order
        order = np.concatenate([order, np.full(k - len(order), order[0])]).astype(np.int64)
        values = np.concatenate([scored[order[:min(k, h * w)]], np.full(k - min(k, h * w), -np.inf)])
        centres = np.stack([order % w + 0.5, order // w + 0.5], axis=-1).astype(F32) * F32(self.ks)
        cand = np.concatenate([centres, np.broadcast_to(np.asarray(state.box, F32)[2:], (k, 2))], axis=1)
        cs, _ = self.score(maps, cand, models, alpha, cf)
        prior = lse(state.log_weights) - math.log(n)
        cand_ll = prior + cs.loglik
        gate = float(state.confidence) < p.redetect_below
        cand_lw = np.where(np.isfinite(values) & (cand_ll > np.max(log_w) + p.redetect_margin) & gate, cand_ll, -np.inf)
        weakest = np.argsort(log_w, kind="stable")[:k]  # lowest first, ties by index
        injected, amb = np.zeros(n, bool), np.zeros(n, bool)
        x, x_prev, log_w = x.copy(), x_prev.copy(), log_w.copy()
        cstates = clip_states(states_from_boxes(cand), *self.hw)
        for c in range(k):
            slot = weakest[c]
            if cand_lw[c] > log_w[slot]:
                x[slot] = x_prev[slot] = cstates[c]
                log_w[slot] = cand_lw[c]
                injected[slot], amb[slot] = True, cs.features.ambiguous[c]
        return x, x_prev, log_w, injected, amb, {"candidates": cand, "candidate_loglik": cand_lw}

    def step(self, state, f, draws: Draws) -> StepResult:
        """One ``kernel.step`` on the frame features ``f`` from ``state`` (both as NumPy or JAX arrays)."""
        p, cfg = self.p, self.cfg
        n = cfg.n_particles
        height, width = self.hw
        maps = self.maps(f)
        models = _models_np(state.models)
        box_prev = np.asarray(state.box, F32)
        # (2) eq. 2 dynamics
        x = propagate(state.particles, state.prev_particles, draws, sigma_pos=p.sigma_pos, sigma_scale=p.sigma_scale,
                      sigma_aspect=p.sigma_aspect, velocity=p.velocity)
        x = clip_states(x, height, width)
        x_prev = np.asarray(state.particles, F32)
        # (3), (5) the weights
        cf = None
        if models.template is not None:
            window = box_prev / F32(self.kc)
            cf = (cf_response(models.template, maps.gray, window, padding=cfg.cf_padding, reg=p.cf_reg,
                              n_orient=cfg.cf_orientations), window)
        sc, alpha = self.score(maps, boxes_from_states(x), models, None, cf)
        log_w = np.asarray(state.log_weights, np.float64) + sc.loglik
        extra = {"loglik": sc.loglik, "ambiguous": sc.features.ambiguous.copy(), "particle_features": sc.features,
                 "scores": sc, "cf": cf}
        injected = np.zeros(n, bool)
        if cfg.redetect_candidates:
            x, x_prev, log_w, injected, amb, rd = self._redetect(maps, state, models, x, x_prev, log_w, alpha, cf)
            extra.update(rd)
            extra["ambiguous"] = np.where(injected, amb, extra["ambiguous"])
        log_w = normalise(log_w)
        est = estimate(x, log_w)
        redetected = float(np.sum(np.exp(log_w[injected]))) > 0.5
        # the models and the confidence at the estimate
        es, _ = self.score(maps, est[None], models, alpha, cf)
        like = float(likelihood(es.rho_color[0], es.rho_saliency[0], alpha, p.lam, self.lam_s()))
        parts = [like] + ([math.log(min(max(es.cf_response[0], CF_LOG_FLOOR), 1.0))] if cfg.cf_size else [])
        confidence = math.exp(sum(parts) / len(parts))
        tracking = confidence >= p.lost_below
        good = bool(es.rho_color[0] <= p.update_max_rho) and tracking
        rate = float(np.clip(p.update_rate, 0.0, 1.0)) if good else 0.0
        ef = es.features

        def blend(old, new, r):
            if old is None:
                return None
            mixed = (1.0 - r) * old.astype(np.float64) + r * new.astype(np.float64)
            tot = mixed.sum(axis=-1, keepdims=True)
            ok = (tot > 0) & (r > 0)
            return np.where(ok, mixed / np.where(tot > 0, tot, 1.0), old).astype(F32)

        bg = models.background
        if bg is not None:
            brate = float(np.clip(p.background_rate, 0.0, 1.0)) if tracking else 0.0
            bg = blend(bg, self.surroundings(maps, est)[0], brate)
        template = models.template
        if template is not None:
            template = self._learn(maps, template, est, good)
        new_models = Models(blend(models.color, ef.color[0], rate), blend(models.saliency, ef.saliency[0], rate),
                            None if ef.cells is None else blend(models.cells, ef.cells[0], rate), bg,
                            None if ef.gradient is None else blend(models.gradient, ef.gradient[0], rate), template)
        # (7) resampling
        n_eff = ess(log_w)
        do_res = n_eff < p.resample_ess * n
        idx, cdf, u = systematic_resample(log_w, draws.u0)
        new_state = TrackerState(
            particles=x[idx] if do_res else x,
            prev_particles=x_prev[idx] if do_res else x_prev,
            log_weights=(np.full(n, -math.log(n)) if do_res else log_w).astype(F32),
            models=new_models, box=est, prev_intensity=np.asarray(f.intensity), confidence=F32(confidence),
            svm=None, t=np.int32(int(state.t) + 1))
        info = {"box": cxcywh_to_xywh(est), "confidence": confidence, "lost": confidence < p.lost_below,
                "ess": n_eff, "alpha": alpha, "rho_color": float(es.rho_color[0]),
                "rho_saliency": float(es.rho_saliency[0]), "rho_gradient": float(es.rho_gradient[0]),
                "contrast": float(es.contrast[0]), "cf_response": float(es.cf_response[0]), "updated": good,
                "svm_score": 0.0, "learned": False, "redetected": redetected,
                "particles": boxes_from_states(x), "particle_weights": np.exp(log_w)}
        extra.update({
            "x": x, "x_prev": x_prev, "log_w": log_w, "injected": injected, "est_ambiguous": bool(ef.ambiguous[0]),
            "ancestors": idx, "cdf": cdf, "u": u, "resampled": do_res, "resample_below": p.resample_ess * n,
            # signed distances of the discrete decisions from their thresholds
            "margins": {"updated": p.update_max_rho - float(es.rho_color[0]), "lost": confidence - p.lost_below,
                        "resampled": p.resample_ess * n - n_eff,
                        "redetected": float(np.sum(np.exp(log_w[injected]))) - 0.5},
        })
        return StepResult(new_state, info, extra)
