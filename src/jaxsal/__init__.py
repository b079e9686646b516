"""jaxsal: visual-saliency and adaptive-SVM particle-filter tracking in JAX.

Chen, Xu, Kuang and Gao (2013), "The Research and Application of Visual
Saliency and Adaptive Support Vector Machine in Target Tracking Field".

Frames are ``H x W x 3`` RGB, ``uint8`` (or float in ``[0, 1]``); boxes in
files and results are OTB ``x, y, w, h`` with 1-based pixel coordinates, and
inside the kernels ``(cx, cy, w, h)`` in 0-based continuous pixel coordinates.

Example:
    >>> import jax, jaxsal
    >>> clip = jaxsal.synthetic.synthetic_clip(n_frames=6, height=64, width=80)
    >>> cfg = jaxsal.config_for("full", n_particles=32, chunk=4)
    >>> _, info = jaxsal.track(jax.random.key(0), cfg, jaxsal.TrackerParams(), clip.frames, clip.boxes[0])
    >>> info.box.shape, info.confidence.shape
    ((6, 4), (6,))
"""

from jaxsal import color, datasets, histogram, metrics, particle, saliency, svm, sweep, synthetic, tracker
from jaxsal.color import hsi_bin_indices, rgb_to_hsi
from jaxsal.config import TRACKER_MODES, Info, TrackerConfig, TrackerParams, TrackerState, config_for
from jaxsal.histogram import bhattacharyya, bhattacharyya_distance, box_histogram, box_histograms
from jaxsal.saliency import fused_saliency, fused_saliency_batch, motion, pft, saliency_maps
from jaxsal.svm import ASVMClassifier
from jaxsal.sweep import evaluate_params, sweep_sequence
from jaxsal.tracker import init, step, track, track_batch

__version__ = "0.1.0"

__all__ = [
    "color",
    "datasets",
    "histogram",
    "metrics",
    "particle",
    "saliency",
    "svm",
    "sweep",
    "synthetic",
    "tracker",
    "rgb_to_hsi",
    "hsi_bin_indices",
    "box_histogram",
    "box_histograms",
    "bhattacharyya",
    "bhattacharyya_distance",
    "pft",
    "motion",
    "fused_saliency",
    "fused_saliency_batch",
    "saliency_maps",
    "ASVMClassifier",
    "TRACKER_MODES",
    "TrackerConfig",
    "TrackerParams",
    "TrackerState",
    "Info",
    "config_for",
    "init",
    "step",
    "track",
    "track_batch",
    "sweep_sequence",
    "evaluate_params",
]
