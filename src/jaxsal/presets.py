"""Named trackers: the paper's Fig. 5 ablation and beyond, each with its own parameters.

A preset is a :class:`~jaxsal.config.TrackerConfig` and the
:class:`~jaxsal.params.TrackerParams` chosen for it, so every mode of an
ablation runs at its own parameters (a mode run at another's parameters says
nothing about the mode). The command line's ``--mode`` words are the preset
names.

* ``color`` (a): colour histograms only (alpha = 0).
* ``saliency`` (b): saliency histograms only (alpha = 1).
* ``fused`` (c): eq. 10's fusion of both.
* ``asvm`` (d): eq. 10 and the ASVM's decision value.
* ``full`` (e): the default tracker: (d) and what the paper lacks for
  footage it was not tuned on (:mod:`jaxsal.appearance`): the background
  ring, the discriminative (background-normalised) colour contrast, the
  correlation template of the target's gradients, and saliency re-detection.
* ``paper``: the paper as printed: one ``lambda`` for both cues, no
  background ring, eq. 10, the ASVM of §3 learning every frame, and §3 (4)'s
  re-detection on every frame without verification.

Every preset's parameters were chosen by 5-fold cross-validation over the
sequences of ``../shared/data/otb`` (``experiments/cross_validate.py``; the record is
``experiments/results/select.md``).

Example:
    >>> from jaxsal.presets import preset
    >>> config, params = preset("color", n_particles=64, lam=20.0)
    >>> config.likelihood, config.n_particles, float(params.lam)
    ('color', 64, 20.0)
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, NamedTuple

from jaxsal.config import TrackerConfig
from jaxsal.params import TrackerParams

__all__ = ["Preset", "PRESETS", "preset", "preset_params"]


class Preset(NamedTuple):
    """A named tracker: ``config`` (TrackerConfig field overrides) and ``params``
    (TrackerParams field overrides of the defaults), with a one-line description."""

    config: Mapping[str, Any]
    params: Mapping[str, float]
    description: str


# Stage 1 (experiments/results/select/color): preset "color"'s 10 knobs (motion model, model updates,
# resampling, the lost gate), 40 random settings, 5-fold CV 0.449; every fold chose the same setting,
# so sharing it as every mode's base leaks no held-out sequence into a later stage's folds.
_STAGE1 = dict(lam=18.81, lam_ring=7.074, sigma_pos=0.3033, sigma_scale=0.002986, sigma_aspect=0.001083, velocity=0.5725,
               update_rate=0.04155, update_max_rho=0.3297, resample_ess=0.2395, lost_below=0.1337)
# Stage 2 (experiments/results/select/<mode>): each mode's own cue knobs on top of stage 1.
_STAGE2: dict[str, dict[str, float]] = {
    "color": {},
    # not selected yet (its stage-2 search was stopped for time): the stage-1 base and the library defaults.
    "asvm": {},
    # 6 random settings of select_saliency.toml, 5-fold CV 0.156 (all-data 0.156); every fold chose 3.
    "saliency": dict(lam_saliency=68.59, w_color=0.02764, w_intensity=0.4535, w_motion=0.2804, sigma_pos=0.1686),
    # 6 random settings of select_paper.toml, 5-fold CV 0.350 (all-data 0.350); every fold chose 0.
    "paper": dict(lam=14.57, svm_weight=3.311, svm_C=0.9534, sigma_pos=0.1451),
    # 6 random settings of select_fused.toml, 5-fold CV 0.383 (all-data 0.400); folds chose 0, 0, 0, 4, 0.
    "fused": dict(lam=18.23, lam_saliency=47.74, saliency_mix=0.3297, lam_ring=2.442),
    # 16 random settings of select_full.toml, 5-fold CV 0.529 (all-data 0.539); folds chose 3, 3, 6, 3, 6.
    "full": dict(lam_cf=44.42, cf_rate=0.009595, cf_sigma=1.884, lam_contrast=23.61, lam_saliency=24.49, saliency_mix=0.2117,
                 svm_weight=2.176, learn_min_conf=0.1643, redetect_below=0.05767),
}
_PAPER_PARAMS = dict(lam_ring=0.0, learn_min_conf=0.0, redetect_below=1.0, redetect_margin=-100.0)


def _params(mode: str, **fixed: float) -> dict[str, float]:
    return {**_STAGE1, **_STAGE2[mode], **fixed}


PRESETS: Mapping[str, Preset] = MappingProxyType({
    "color": Preset(dict(likelihood="color"), _params("color"), "(a) colour histograms only"),
    "saliency": Preset(dict(likelihood="saliency"), _params("saliency"), "(b) saliency histograms only"),
    "fused": Preset(dict(likelihood="fused"), _params("fused"), "(c) eq. 10: colour and saliency fused"),
    "asvm": Preset(dict(likelihood="fused", svm_budget=64), _params("asvm"), "(d) eq. 10 + the ASVM"),
    "full": Preset(dict(likelihood="fused", svm_budget=64, redetect_candidates=8, surround=2.5, cf_size=32), _params("full"),
                   "(e) the default: eq. 10, ring, contrast, correlation template, ASVM, re-detection"),
    "paper": Preset(dict(likelihood="fused", single_lambda=True, svm_budget=64, redetect_candidates=8, ring=0.0), _params("paper", **_PAPER_PARAMS),
                    "the paper as printed: one lambda, no ring, eq. 10, ASVM every frame, re-detection every frame"),
})

_CONFIG_FIELDS = {f.name for f in dataclasses.fields(TrackerConfig)}


def preset_params(name: str) -> TrackerParams:
    """The :class:`TrackerParams` of preset ``name``."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; presets are {', '.join(PRESETS)}")
    return TrackerParams(**PRESETS[name].params)


def preset(name: str, **overrides) -> tuple[TrackerConfig, TrackerParams]:
    """The ``(config, params)`` of preset ``name``, with ``overrides`` of either's fields.

    Args:
      name: a key of :data:`PRESETS`.
      **overrides: :class:`TrackerConfig` fields (``n_particles=128``) and
        :class:`TrackerParams` fields (``lam=20.0``) in any mix.

    Raises:
      ValueError: an unknown preset or field name.
    """
    params = preset_params(name)
    unknown = [k for k in overrides if k not in _CONFIG_FIELDS and k not in TrackerParams._fields]
    if unknown:
        raise ValueError(f"unknown TrackerConfig / TrackerParams field(s): {', '.join(unknown)}")
    cfg = {**PRESETS[name].config, **{k: v for k, v in overrides.items() if k in _CONFIG_FIELDS}}
    prm = {k: v for k, v in overrides.items() if k in TrackerParams._fields}
    return TrackerConfig(**cfg), params._replace(**prm)
