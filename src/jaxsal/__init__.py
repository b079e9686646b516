"""jaxsal: visual-saliency and adaptive-SVM particle-filter tracking in JAX.

Chen, Xu, Kuang and Gao (2013), "The Research and Application of Visual
Saliency and Adaptive Support Vector Machine in Target Tracking Field".

Frames are ``H x W x 3`` RGB, ``uint8`` (or float in ``[0, 1]``); boxes in
files and results are OTB ``x, y, w, h`` with 1-based pixel coordinates, and
inside the kernels ``(cx, cy, w, h)`` in 0-based continuous pixel coordinates.

Layers: the traceable core (:mod:`~jaxsal.color`, :mod:`~jaxsal.histogram`,
:mod:`~jaxsal.saliency`, :mod:`~jaxsal.particle`, :mod:`~jaxsal.appearance`,
:mod:`~jaxsal.redetect`, :mod:`~jaxsal.svm`, and :func:`jaxsal.kernel.build`,
the tracker's pure ``features`` / ``init`` / ``step``); the checked wrappers
(:func:`track`, :func:`track_batch`, :func:`init`, :func:`step`); evaluation
(:mod:`~jaxsal.datasets`, :mod:`~jaxsal.metrics`, :mod:`~jaxsal.sweep`).

Example:
    >>> import jax, jaxsal
    >>> clip = jaxsal.synthetic.synthetic_clip(n_frames=6, height=64, width=80)
    >>> config, params = jaxsal.preset("full", n_particles=32, chunk=4)
    >>> _, info = jaxsal.track(jax.random.key(0), config, params, clip.frames, clip.boxes[0])
    >>> info.box.shape, info.confidence.shape
    ((6, 4), (6,))
"""

from jaxsal import boxes, color, datasets, histogram, kernel, metrics, particle, presets, saliency, svm, sweep, synthetic, tracker
from jaxsal.config import TrackerConfig
from jaxsal.histogram import bhattacharyya, bhattacharyya_distance, box_histogram, box_histograms
from jaxsal.kernel import Kernel, build
from jaxsal.opencv import Tracker
from jaxsal.params import TrackerParams, param_problems, stack_params
from jaxsal.presets import PRESETS, preset
from jaxsal.saliency import fused_saliency, pft, saliency_maps
from jaxsal.state import Features, Info, TrackerState
from jaxsal.svm import ASVMClassifier
from jaxsal.tracker import init, step, track, track_batch, track_chunks

__version__ = "0.2.0"

__all__ = [
    "boxes",
    "color",
    "datasets",
    "histogram",
    "kernel",
    "metrics",
    "particle",
    "presets",
    "saliency",
    "svm",
    "sweep",
    "synthetic",
    "tracker",
    "TrackerConfig",
    "TrackerParams",
    "TrackerState",
    "Tracker",
    "Features",
    "Info",
    "Kernel",
    "PRESETS",
    "ASVMClassifier",
    "bhattacharyya",
    "bhattacharyya_distance",
    "box_histogram",
    "box_histograms",
    "build",
    "fused_saliency",
    "init",
    "param_problems",
    "pft",
    "preset",
    "saliency_maps",
    "stack_params",
    "step",
    "track",
    "track_batch",
    "track_chunks",
]
