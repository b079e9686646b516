"""The tracker's static configuration: :class:`TrackerConfig` (hashable; it sets shapes).

Everything that sets an array shape or a branch of the traced kernel is a
field here: particle count, histogram bins and sampling grids, working sizes,
the ASVM buffer, how many re-detection candidates. A new config compiles
anew; every float knob lives in :class:`jaxsal.params.TrackerParams` instead.
The named combinations of the paper's Fig. 5 ablation and beyond are the
presets of :mod:`jaxsal.presets`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxsal.color import n_color_bins
from jaxsal.histogram import GRADIENTS

__all__ = [
    "LIKELIHOODS",
    "HISTOGRAM_GRADIENTS",
    "TrackerConfig",
    "SVM_POSITIVES",
    "SVM_NEGATIVES",
    "N_SVM_SAMPLES",
]

# eq. 10's alpha: 0 (colour only), 1 (saliency only), or the paper's
# alpha_t = mean(rho_c) / (mean(rho_c) + mean(rho_s)).
LIKELIHOODS = ("color", "saliency", "fused")

# What the derivative of a box histogram with respect to its box is: "none" (0: floor reads) or
# "bilinear" (a smoothed derivative; the values are the same). See jaxsal.histogram.
HISTOGRAM_GRADIENTS = GRADIENTS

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


def _require_int(config, name: str, low: int) -> None:
    v = getattr(config, name)
    if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < low:
        what = "a positive integer" if low == 1 else f"an integer >= {low}"
        raise ValueError(f"{name} must be {what}, got {v!r}")
    object.__setattr__(config, name, int(v))


@dataclasses.dataclass(frozen=True)
class TrackerConfig:
    """Static, shape-setting configuration (hashable).

    Attributes:
      n_particles: ``N``.
      likelihood: eq. 10's cue mixing, one of :data:`LIKELIHOODS`: ``"color"``
        (alpha = 0), ``"saliency"`` (alpha = 1) or ``"fused"`` (the paper's alpha_t).
      single_lambda: eq. 10 as printed, one ``lambda`` for both cues (the
        saliency term uses ``lam``, not ``lam_saliency``).
      color_bins: ``(n_h, n_s, n_i)`` of the HSI histogram (m = product).
      saliency_bins: ``m_s`` of ``H_s``.
      grid: ``G``, samples per side of a box's colour histogram.
      saliency_grid: samples per side of a box's saliency histogram (the map is
        ``k`` times smaller than the frame, so fewer are needed).
      long_side: saliency working size (long side, pixels).
      color_long_side: the colour bin map is computed on the frame
        box-downsampled to this long side (0: full resolution).
      chunk: frames whose features are computed together (memory bound).
      color_cells: spatial layout of the colour cue: one histogram per cell of
        a ``c x c`` grid over the box (1: the paper's one histogram per box).
      ring: scale of the background ring around each particle's box whose
        colour histogram feeds the ``lam_ring`` term and the contrast (0: no
        ring, the paper).
      surround: scale of the region around the estimate whose colours form
        the background model of the discriminative colour cue (0: off, the paper).
      gradient_bins: orientation bins of the shape cue (0: off, the paper).
      gradient_cells: cells per side of the gradient descriptor.
      gradient_grid: samples per side of a box's gradient descriptor.
      cf_size: side ``S`` of the correlation template's window in pixels
        (0: off, the paper); :mod:`jaxsal.correlation`.
      cf_padding: the window is this many times the target's width and height.
      cf_orientations: gradient-orientation channels of the template.
      scale_steps: explicit scale search after the estimate: the estimate's box
        at this many scales ``scale_step^k`` (``k`` centred on 0) is scored by
        every cue (the correlation template at each scale's own window), and
        the estimate and the particles move towards the best scale by
        ``scale_rate`` (0: off, the paper). Odd, so that 1 is among them.
      scale_step: ratio between neighbouring scales of the search.
      dsst_scales: a discriminative scale filter (DSST, :mod:`jaxsal.scale_filter`)
        over this many scales ``dsst_step^k`` after the estimate; the estimate
        and the particles move towards its peak by ``scale_rate`` (0: off, the
        paper). Odd. Not with ``scale_steps``.
      dsst_step: ratio between neighbouring scales of the scale filter.
      dsst_size: side ``P`` in pixels of each scale's resampled patch (a multiple of 4).
      svm_budget: ASVM buffer capacity ``B`` (0: no ASVM, eq. 10 alone).
      svm_iters: warm-started SMO pair updates per frame.
      redetect_candidates: saliency peaks scored per frame for §3 (4)'s
        re-detection (0: off); each becomes a candidate that replaces a weakest particle.
      record_particles: also return every frame's particle cloud in
        :attr:`jaxsal.state.Info.particles` and ``particle_weights`` (``N`` boxes
        and weights per frame: memory ``T x N x 5`` floats; the command
        line's ``--video`` turns it on to draw them). Off, both are ``None``.
      histogram_gradient: the box histograms' derivative with respect to the
        boxes, one of :data:`HISTOGRAM_GRADIENTS` (see :mod:`jaxsal.histogram`):
        ``"none"`` (0 almost everywhere: pixels are read at ``floor`` of the
        coordinates) or ``"bilinear"`` (the derivative of bilinearly
        interpolated reads). Only derivatives change, never a value or a box:
        :mod:`jaxsal.tune` sets it for its gradient programs.
    """

    n_particles: int = 256
    likelihood: str = "fused"
    single_lambda: bool = False
    color_bins: tuple[int, int, int] = (8, 8, 4)
    saliency_bins: int = 16
    grid: int = 24
    saliency_grid: int = 12
    long_side: int = 128
    color_long_side: int = 0
    chunk: int = 32
    color_cells: int = 1
    ring: float = 1.6
    surround: float = 0.0
    gradient_bins: int = 0
    gradient_cells: int = 4
    gradient_grid: int = 16
    cf_size: int = 0
    cf_padding: float = 2.5
    cf_orientations: int = 6
    scale_steps: int = 0
    scale_step: float = 1.04
    dsst_scales: int = 0
    dsst_step: float = 1.02
    dsst_size: int = 16
    svm_budget: int = 0
    svm_iters: int = 8
    redetect_candidates: int = 0
    record_particles: bool = False
    histogram_gradient: str = "none"

    def __post_init__(self):
        if self.likelihood not in LIKELIHOODS:
            raise ValueError(f"likelihood must be one of {LIKELIHOODS}, got {self.likelihood!r}")
        if self.histogram_gradient not in HISTOGRAM_GRADIENTS:
            raise ValueError(f"histogram_gradient must be one of {HISTOGRAM_GRADIENTS}, got {self.histogram_gradient!r}")
        for name in ("n_particles", "saliency_bins", "grid", "saliency_grid", "long_side", "chunk", "color_cells",
                     "gradient_cells", "gradient_grid", "cf_orientations", "dsst_size"):
            _require_int(self, name, 1)
        for name in ("svm_budget", "svm_iters", "redetect_candidates", "color_long_side", "gradient_bins", "cf_size", "scale_steps", "dsst_scales"):
            _require_int(self, name, 0)
        if len(self.color_bins) != 3 or min(self.color_bins) < 1:
            raise ValueError(f"color_bins must be three positive integers, got {self.color_bins!r}")
        if 0 < self.svm_budget < N_SVM_SAMPLES:
            raise ValueError(f"svm_budget must be 0 or at least {N_SVM_SAMPLES} (one frame's samples), got {self.svm_budget}")
        if self.redetect_candidates > self.n_particles:
            raise ValueError(f"redetect_candidates ({self.redetect_candidates}) cannot exceed n_particles ({self.n_particles})")
        for name in ("ring", "surround"):
            v = getattr(self, name)
            if v != 0 and not v > 1:
                raise ValueError(f"{name} must be 0 (off) or a scale > 1, got {v}")
            object.__setattr__(self, name, float(v))
        if self.cf_size and self.cf_size < 8:
            raise ValueError(f"cf_size must be 0 (off) or at least 8, got {self.cf_size}")
        if not self.cf_padding > 1:
            raise ValueError(f"cf_padding must be > 1, got {self.cf_padding}")
        object.__setattr__(self, "cf_padding", float(self.cf_padding))
        if self.scale_steps and self.scale_steps % 2 == 0:
            raise ValueError(f"scale_steps must be 0 (off) or odd, got {self.scale_steps}")
        if not self.scale_step > 1:
            raise ValueError(f"scale_step must be > 1, got {self.scale_step}")
        object.__setattr__(self, "scale_step", float(self.scale_step))
        if self.dsst_scales and (self.dsst_scales % 2 == 0 or self.dsst_scales < 3):
            raise ValueError(f"dsst_scales must be 0 (off) or odd and at least 3, got {self.dsst_scales}")
        if self.dsst_scales and self.scale_steps:
            raise ValueError("dsst_scales and scale_steps are two scale estimators: switch on one of them")
        if self.dsst_size % 4:
            raise ValueError(f"dsst_size must be a multiple of 4 (the scale filter's feature cells), got {self.dsst_size}")
        if not self.dsst_step > 1:
            raise ValueError(f"dsst_step must be > 1, got {self.dsst_step}")
        object.__setattr__(self, "dsst_step", float(self.dsst_step))
        for name in ("record_particles", "single_lambda"):
            v = getattr(self, name)
            if not isinstance(v, (bool, np.bool_)):
                raise TypeError(f"{name} must be True or False, got {v!r}")
            object.__setattr__(self, name, bool(v))
        object.__setattr__(self, "color_bins", tuple(int(b) for b in self.color_bins))

    def replace(self, **changes) -> TrackerConfig:
        """A copy with ``changes`` (validated like a new config)."""
        return dataclasses.replace(self, **changes)

    @property
    def n_color(self) -> int:
        """``m``, the number of joint HSI bins."""
        return n_color_bins(self.color_bins)

    @property
    def gradient_dim(self) -> int:
        """Length of a box's gradient descriptor (0 without the shape cue)."""
        return self.gradient_cells**2 * self.gradient_bins

    @property
    def feature_dim(self) -> int:
        """Dimension of a box's ASVM feature: the square roots of its histograms."""
        return self.n_color + self.saliency_bins + self.gradient_dim
