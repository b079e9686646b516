"""The per-variant columns of the variant experiments (scale_search, scale_filter, grid_samples):
each variant's AUC array is ``(targets, seeds)``, compared with a reference variant's."""

from __future__ import annotations

import numpy as np

__all__ = ["seed_span", "better_worse"]


def seed_span(auc) -> str:
    """``"min-max"`` of the variant's mean AUC per seed (over the targets)."""
    seed_means = np.asarray(auc).mean(axis=0)
    return f"{seed_means.min():.3f}-{seed_means.max():.3f}"


def better_worse(auc, ref, by: float = 0.01) -> str:
    """``"better / worse"``: targets whose mean AUC over seeds is above / below the reference's by more than ``by``."""
    d = np.asarray(auc).mean(axis=1) - np.asarray(ref).mean(axis=1)
    return f"{int(np.sum(d > by))} / {int(np.sum(d < -by))}"
