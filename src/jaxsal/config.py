"""Tracker configuration, parameters, state and per-frame outputs (the tracker's types).

:class:`TrackerConfig` is static (hashable; it sets shapes), :class:`TrackerParams`
is a pytree of float leaves (vmappable), :class:`TrackerState` is carried
through ``lax.scan`` and :class:`Info` is returned per frame. See
:mod:`jaxsal.tracker` for what the tracker does with them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from jaxsal.color import n_color_bins
from jaxsal.svm import SVMState

__all__ = [
    "MODES",
    "TRACKER_MODES",
    "config_for",
    "TrackerConfig",
    "TrackerParams",
    "PARAM_RANGES",
    "PARAM_OPEN_LOW",
    "param_problems",
    "TrackerState",
    "Features",
    "Info",
    "xywh_to_cxcywh",
    "cxcywh_to_xywh",
]

MODES = ("color", "saliency", "fused")


@dataclasses.dataclass(frozen=True)
class TrackerConfig:
    """Static, shape-setting configuration (hashable).

    Attributes:
      n_particles: ``N``.
      mode: ``"color"`` (alpha = 0), ``"saliency"`` (alpha = 1) or ``"fused"`` (eq. 10).
      color_bins: ``(n_h, n_s, n_i)`` of the HSI histogram (m = product).
      saliency_bins: ``m_s`` of ``H_s``.
      grid: ``G``, samples per side of a box's colour histogram.
      saliency_grid: samples per side of a box's saliency histogram (the map is
        ``k`` times smaller than the frame, so fewer are needed).
      long_side: saliency working size (long side, pixels).
      color_long_side: the colour bin map is computed on the frame
        box-downsampled to this long side (0: full resolution).
      chunk: frames whose features are computed together (memory bound).
      ring: scale of the background ring around each particle's box whose
        colour histogram feeds the ``lam_ring`` term (0: no ring, the paper).
      svm_budget: ASVM buffer capacity ``B`` (0: no ASVM, eq. 10 alone).
      svm_iters: warm-started SMO pair updates per frame.
      redetect: saliency peaks scored per frame for §3 (4)'s re-detection
        (0: off); each becomes a candidate that replaces a weakest particle.
      record_particles: also return every frame's particle cloud in
        :attr:`Info.particles` and :attr:`Info.particle_weights` (``N`` boxes
        and weights per frame: memory ``T x N x 5`` floats; the command
        line's ``--video`` turns it on to draw them). Off, both are ``None``.
    """

    n_particles: int = 256
    mode: str = "fused"
    color_bins: tuple[int, int, int] = (8, 8, 4)
    saliency_bins: int = 16
    grid: int = 24
    saliency_grid: int = 12
    long_side: int = 128
    color_long_side: int = 0
    chunk: int = 32
    ring: float = 1.6
    svm_budget: int = 0
    svm_iters: int = 8
    redetect: int = 0
    record_particles: bool = False

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        for name in ("n_particles", "saliency_bins", "grid", "saliency_grid", "long_side", "chunk"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        if len(self.color_bins) != 3 or min(self.color_bins) < 1:
            raise ValueError(f"color_bins must be three positive integers, got {self.color_bins!r}")
        for name in ("svm_budget", "svm_iters", "redetect"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 0:
                raise ValueError(f"{name} must be a non-negative integer, got {v!r}")
        if 0 < self.svm_budget < N_SVM_SAMPLES:
            raise ValueError(f"svm_budget must be 0 or at least {N_SVM_SAMPLES} (one frame's samples), got {self.svm_budget}")
        if self.redetect > self.n_particles:
            raise ValueError(f"redetect ({self.redetect}) cannot exceed n_particles ({self.n_particles})")
        if self.ring != 0 and not self.ring > 1:
            raise ValueError(f"ring must be 0 (off) or a scale > 1, got {self.ring}")
        if self.color_long_side < 0:
            raise ValueError(f"color_long_side must be >= 0, got {self.color_long_side}")
        if not isinstance(self.record_particles, (bool, np.bool_)):
            raise TypeError(f"record_particles must be True or False, got {self.record_particles!r}")
        object.__setattr__(self, "record_particles", bool(self.record_particles))
        object.__setattr__(self, "color_bins", tuple(int(b) for b in self.color_bins))

    @property
    def n_color(self) -> int:
        return n_color_bins(self.color_bins)

    @property
    def feature_dim(self) -> int:
        """Dimension of a box's ASVM feature: the square roots of both histograms."""
        return self.n_color + self.saliency_bins


# Boxes the ASVM learns from each frame, relative to the estimate (cx, cy in box
# widths/heights, scale factor): 2 positives, 10 negatives (8 around at
# neg_distance, one too small and one too large: both have IoU ~ 0.25).
SVM_POSITIVES = ((0.0, 0.0, 1.0), (0.0, 0.0, 0.92))
SVM_NEGATIVES = (
    (1.0, 0.0, 1.0), (-1.0, 0.0, 1.0), (0.0, 1.0, 1.0), (0.0, -1.0, 1.0),
    (0.7, 0.7, 1.0), (-0.7, 0.7, 1.0), (0.7, -0.7, 1.0), (-0.7, -0.7, 1.0),
    (0.0, 0.0, 0.5), (0.0, 0.0, 2.0),
)
N_SVM_SAMPLES = len(SVM_POSITIVES) + len(SVM_NEGATIVES)

# Ablation modes of the paper's Fig. 5 and beyond: name -> TrackerConfig fields.
TRACKER_MODES = {
    "color": dict(mode="color"),
    "saliency": dict(mode="saliency"),
    "fused": dict(mode="fused"),
    "asvm": dict(mode="fused", svm_budget=64),
    "full": dict(mode="fused", svm_budget=64, redetect=8),
}


def config_for(mode: str, **overrides) -> "TrackerConfig":
    """The :class:`TrackerConfig` of an ablation mode: (a) ``color``, (b) ``saliency``,
    (c) ``fused`` (eq. 10), (d) ``asvm`` (+ ASVM), (e) ``full`` (+ saliency re-detection)."""
    if mode not in TRACKER_MODES:
        raise ValueError(f"mode must be one of {tuple(TRACKER_MODES)}, got {mode!r}")
    return TrackerConfig(**{**TRACKER_MODES[mode], **overrides})


class TrackerParams(NamedTuple):
    """Every float knob of the tracker, a pytree of scalars (or ``(P,)`` arrays for a batch).

    The defaults are the best of a 32-configuration random search of the
    ``full`` mode on the six dev targets (``experiments/tune.py --mode full
    --configs 32 --seed 1``, results in ``experiments/results/tune_full.json``),
    rounded; one default for every sequence. The paper's own choices are
    ``lam_saliency = lam``, ``lam_ring = 0``, ``gamma = 0`` (eq. 10 alone) and
    1/3 for each saliency weight.

    Attributes:
      lam: ``lambda`` of eq. 10 for the colour term.
      lam_saliency: ``lambda`` for the saliency term (the paper uses one
        ``lambda`` for both: ``lam_saliency = lam``).
      lam_ring: weight of the background-contrast factor
        ``exp(-lam_ring BC(ring, q))`` (0: the paper's eq. 10 alone).
      sigma_pos: position noise, a fraction of the box's width / height (eq. 2's ``v``).
      sigma_scale: log-scale noise (shared by width and height).
      sigma_aspect: independent log-width / log-height noise.
      velocity: second-order term of eq. 2's ``A`` (0: random walk, 1: constant velocity).
      init_spread: factor on the noise for the initial particle cloud.
      w_color, w_intensity, w_motion: eq. 9's ``w_c, w_I, w_M``.
      pft_sigma: PFT smoothing (working-size pixels).
      update_rate: target-model forgetting rate.
      update_max_rho: the models update only when ``rho_c`` at the estimate is at most this.
      resample_ess: resample when ESS < this fraction of N.
      lost_below: ``lost`` when confidence is below this.
      gamma: weight of the ASVM decision value in the log-weights (0: eq. 10 alone).
      svm_C, svm_p, svm_l: the ASVM's box constraint, RBF width ``p`` and
        Algorithm 2's threshold ``l`` (paper: 4).
      svm_saliency_weight: ``beta``, the saliency histogram's weight in the
        ASVM feature (:func:`jaxsal.appearance.features`).
      neg_distance: offset of the negative samples, in box sizes.
      learn_min_conf: the ASVM learns from a frame only when the confidence is at least this.
      redetect_below: re-detection runs when the last frame's confidence is
        below this (1: every frame, 0: never). Default 0: on the six dev
        targets no gate paid off (``experiments/sweeps/redetect_dev.toml``, a
        5 x 5 grid with ``redetect_margin``; then 3 seeds,
        ``experiments/results/select_defaults.md``: never 0.559 mean AUC,
        0.04 with margin 0 0.544, the earlier 0.08 without verification
        0.528), because saliency peaks on look-alikes win when the tracker is
        unsure. For sequences with jumps or long occlusions, 0.04 with
        ``redetect_margin = 0`` is the best gate of that grid; the synthetic
        jump test uses 0.08.
      redetect_margin: a re-detection candidate replaces a particle only when
        its log-likelihood beats the best particle's by this much (and the
        weakest particle's): a verification step, so an uncertain tracker does
        not jump to a look-alike. -100: no verification (any candidate better
        than the weakest particle enters); default 0, the best margin at
        every gate of the dev grid.
    """

    lam: ArrayLike = 17.5
    lam_saliency: ArrayLike = 40.0
    lam_ring: ArrayLike = 6.0
    sigma_pos: ArrayLike = 0.23
    sigma_scale: ArrayLike = 0.004
    sigma_aspect: ArrayLike = 0.005
    velocity: ArrayLike = 0.12
    init_spread: ArrayLike = 1.0
    w_color: ArrayLike = 1.0 / 3.0
    w_intensity: ArrayLike = 1.0 / 3.0
    w_motion: ArrayLike = 1.0 / 3.0
    pft_sigma: ArrayLike = 3.2
    update_rate: ArrayLike = 0.1
    update_max_rho: ArrayLike = 0.31
    resample_ess: ArrayLike = 0.22
    lost_below: ArrayLike = 0.1
    gamma: ArrayLike = 2.4
    svm_C: ArrayLike = 1.4
    svm_p: ArrayLike = 1.0
    svm_l: ArrayLike = 4.0
    svm_saliency_weight: ArrayLike = 0.94
    neg_distance: ArrayLike = 0.79
    learn_min_conf: ArrayLike = 0.48
    redetect_below: ArrayLike = 0.0
    redetect_margin: ArrayLike = 0.0

    def as_arrays(self) -> TrackerParams:
        """The same parameters as float32 JAX arrays (what the jitted core takes)."""
        return TrackerParams(*(jnp.asarray(v, jnp.float32) for v in self))


# The valid interval ``[low, high]`` of every TrackerParams field (math.inf: unbounded).
# Closed at both ends, except that the fields in PARAM_OPEN_LOW must be strictly
# above their ``low`` (``pft_sigma`` in ``(0, inf)``, not ``[0, inf)``).
PARAM_RANGES: dict[str, tuple[float, float]] = {
    "lam": (0.0, math.inf),
    "lam_saliency": (0.0, math.inf),
    "lam_ring": (0.0, math.inf),
    "sigma_pos": (0.0, math.inf),
    "sigma_scale": (0.0, math.inf),
    "sigma_aspect": (0.0, math.inf),
    "velocity": (0.0, 1.0),
    "init_spread": (0.0, math.inf),
    "w_color": (0.0, math.inf),
    "w_intensity": (0.0, math.inf),
    "w_motion": (0.0, math.inf),
    "pft_sigma": (0.0, math.inf),
    "update_rate": (0.0, 1.0),
    "update_max_rho": (0.0, 1.0),
    "resample_ess": (0.0, 1.0),
    "lost_below": (0.0, 1.0),
    "gamma": (0.0, math.inf),
    "svm_C": (0.0, math.inf),
    "svm_p": (0.0, math.inf),
    "svm_l": (1.0, math.inf),
    "svm_saliency_weight": (0.0, math.inf),
    "neg_distance": (0.0, math.inf),
    "learn_min_conf": (0.0, 1.0),
    "redetect_below": (0.0, 1.0),
    "redetect_margin": (-100.0, 100.0),
}

# Fields whose lower bound in PARAM_RANGES is exclusive (they must be > low).
PARAM_OPEN_LOW: frozenset[str] = frozenset({"pft_sigma", "svm_C", "svm_p", "neg_distance"})

_SALIENCY_WEIGHTS = ("w_color", "w_intensity", "w_motion")


def _fmt(x: float) -> str:
    return format(x, ".10g")


def param_problems(params: TrackerParams | Mapping[str, Any]) -> list[str]:
    """The problems of scalar parameters, one human-readable line each; ``[]`` when valid.

    ``params`` is a :class:`TrackerParams` of scalars or a mapping ``name -> value``
    (fields it leaves out take the :class:`TrackerParams` defaults; an unknown name
    is a problem). Checked, in field order: the value is a real number (not a bool,
    a string or complex), a scalar, not NaN, finite, and inside
    :data:`PARAM_RANGES` (strictly above the low bound for :data:`PARAM_OPEN_LOW`);
    then that ``w_color, w_intensity, w_motion`` are not all 0. Pure NumPy.

    >>> param_problems(TrackerParams())
    []
    >>> param_problems({"sigma_pos": -0.1, "lam": float("nan")})
    ['lam is NaN', 'sigma_pos = -0.1 is below its minimum 0']
    """
    if isinstance(params, TrackerParams):
        values = dict(zip(TrackerParams._fields, params))
        problems = []
    elif isinstance(params, Mapping):
        problems = [f"unknown parameter {k!r}" for k in params if k not in PARAM_RANGES]
        values = {**TrackerParams()._asdict(), **{k: v for k, v in params.items() if k in PARAM_RANGES}}
    else:
        return [f"params must be a TrackerParams or a mapping, got {type(params).__name__}"]
    numbers: dict[str, float] = {}
    for name in TrackerParams._fields:
        v = values[name]
        if isinstance(v, (bool, np.bool_)):
            problems.append(f"{name} = {v!r} is a bool, not a number")
            continue
        try:
            a = np.asarray(v)
        except Exception:  # noqa: BLE001 - anything that is not array-like
            problems.append(f"{name} = {v!r} is not a number")
            continue
        if a.dtype == np.bool_ or not np.issubdtype(a.dtype, np.number) or np.issubdtype(a.dtype, np.complexfloating):
            problems.append(f"{name} = {v!r} is not a real number")
            continue
        if a.ndim != 0:
            problems.append(f"{name} is not a scalar (shape {a.shape})")
            continue
        x = float(a)
        if math.isnan(x):
            problems.append(f"{name} is NaN")
            continue
        if math.isinf(x):
            problems.append(f"{name} is {'inf' if x > 0 else '-inf'}")
            continue
        with np.errstate(over="ignore", under="ignore"):
            x32 = float(np.float32(x))  # the tracker runs in float32
        if math.isinf(x32):
            problems.append(f"{name} = {x:g} overflows float32 (the tracker's precision)")
            continue
        low, high = PARAM_RANGES[name]
        if name in PARAM_OPEN_LOW and x32 <= low:  # e.g. 1e-46 is 0 in float32
            problems.append(f"{name} = {_fmt(x)} must be above {_fmt(low)}" + (" in float32" if x > low else ""))
        elif x < low:
            problems.append(f"{name} = {_fmt(x)} is below its minimum {_fmt(low)}")
        elif x > high:
            problems.append(f"{name} = {_fmt(x)} is above its maximum {_fmt(high)}")
        numbers[name] = x
    if all(numbers.get(w) == 0.0 for w in _SALIENCY_WEIGHTS):
        problems.append(", ".join(_SALIENCY_WEIGHTS) + " are all 0")
    return problems


class TrackerState(NamedTuple):
    """Carried arrays.

    Attributes:
      particles: ``(N, 4)`` states ``(cx, cy, log w, log h)``.
      prev_particles: ``(N, 4)`` states one frame earlier (eq. 2's second order).
      log_weights: ``(N,)`` normalised log-weights.
      color_model: ``(m,)`` target colour histogram ``q``.
      saliency_model: ``(m_s,)`` target saliency histogram.
      box: ``(4,)`` last estimate ``(cx, cy, w, h)``.
      prev_intensity: ``(h, w)`` working-size intensity of the last frame (motion).
      confidence: ``()`` confidence of the last frame.
      svm: :class:`jaxsal.svm.SVMState` of the ASVM, or ``None`` without one.
      t: ``()`` int32 frame index of the last frame seen.
    """

    particles: jax.Array
    prev_particles: jax.Array
    log_weights: jax.Array
    color_model: jax.Array
    saliency_model: jax.Array
    box: jax.Array
    prev_intensity: jax.Array
    confidence: jax.Array
    svm: SVMState | None
    t: jax.Array


class Features(NamedTuple):
    """Frame-only features (no dependence on ``TrackerParams`` except ``pft_sigma``).

    Attributes:
      bins: ``(Hc, Wc)`` int32 HSI bin map (``Hc = H`` unless ``color_long_side``).
      saliency: ``(3, h, w)`` float32 ``(S_c, S_I, S_M)`` at the working size.
      intensity: ``(h, w)`` working-size intensity (the next frame's motion reference).
    """

    bins: jax.Array
    saliency: jax.Array
    intensity: jax.Array


class Info(NamedTuple):
    """Per-frame outputs.

    Attributes:
      box: ``(4,)`` OTB ``(x, y, w, h)``, 1-based.
      confidence: eq. 10's likelihood at the estimate, in ``[0, 1]``.
      lost: ``confidence < lost_below``.
      ess: effective sample size before resampling.
      alpha: eq. 10's ``alpha_t``.
      rho_color, rho_saliency: Bhattacharyya distances of the estimate to the models.
      updated: whether the target models were updated.
      svm_score: ASVM decision value at the estimate (0 without an ASVM).
      learned: whether the ASVM learned from this frame.
      redetected: whether a re-detection candidate carries most of the weight.
      particles: ``None`` unless ``TrackerConfig.record_particles``: the
        ``(N, 4)`` particle boxes ``(cx, cy, w, h)`` (0-based continuous, the
        tracker's internal convention, not OTB's) whose weighted mean is this
        frame's estimate, i.e. after the dynamics, re-detection and weighting
        and before resampling. Frame 0 of :func:`jaxsal.tracker.track` holds
        the initial cloud (whose mean is near, not at, the given box).
      particle_weights: ``None`` unless ``record_particles``: their ``(N,)``
        normalised weights (summing to 1). The estimate is the weighted mean
        of ``(cx, cy, log w, log h)``: ``cx = sum(weights * particles[:, 0])``,
        ``w = exp(sum(weights * log(particles[:, 2])))``.
    """

    box: jax.Array
    confidence: jax.Array
    lost: jax.Array
    ess: jax.Array
    alpha: jax.Array
    rho_color: jax.Array
    rho_saliency: jax.Array
    updated: jax.Array
    svm_score: jax.Array
    learned: jax.Array
    redetected: jax.Array
    particles: jax.Array | None = None
    particle_weights: jax.Array | None = None


def xywh_to_cxcywh(box: ArrayLike) -> jax.Array:
    """OTB ``(x, y, w, h)`` (1-based) -> ``(cx, cy, w, h)`` (0-based continuous)."""
    b = jnp.asarray(box, jnp.float32)
    return jnp.stack([b[..., 0] - 1.0 + b[..., 2] / 2, b[..., 1] - 1.0 + b[..., 3] / 2, b[..., 2], b[..., 3]], axis=-1)


def cxcywh_to_xywh(box: ArrayLike) -> jax.Array:
    """``(cx, cy, w, h)`` (0-based continuous) -> OTB ``(x, y, w, h)`` (1-based)."""
    b = jnp.asarray(box, jnp.float32)
    return jnp.stack([b[..., 0] + 1.0 - b[..., 2] / 2, b[..., 1] + 1.0 - b[..., 3] / 2, b[..., 2], b[..., 3]], axis=-1)
