"""OTB-style success and precision plots (optional: needs matplotlib, ``pip install 'jaxsal[plot]'``)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from jaxsal.metrics import PRECISION_THRESHOLDS, SUCCESS_THRESHOLDS

__all__ = ["PlotUnavailable", "pyplot", "otb_plots", "sweep_plots"]


class PlotUnavailable(RuntimeError):
    """matplotlib is not installed."""


def pyplot():
    """``matplotlib.pyplot`` with the non-interactive Agg backend; :class:`PlotUnavailable` without matplotlib."""
    try:
        import matplotlib
    except ImportError:
        raise PlotUnavailable("plotting needs matplotlib: pip install 'jaxsal[plot]'") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def otb_plots(curves: Mapping[str, Mapping], out: str | Path, *, title: str = "", prefix: str = "") -> list[Path]:
    """Draw the success (AUC in the legend) and precision (P@20) plots of several trackers.

    Args:
      curves: ``{tracker: group}`` where a group is :func:`jaxsal.metrics.summarize`'s
        ``"mean"`` (or a ``"per_attribute"`` entry): ``success_curve``,
        ``precision_curve``, ``auc``, ``precision_20``.
      out: folder for ``<prefix>success.png`` and ``<prefix>precision.png``.
      title: appended to the plot titles (e.g. an attribute).

    Returns:
      The two paths written.
    """
    plt = pyplot()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for kind, key, xs, xlabel, score in (
        ("success", "success_curve", SUCCESS_THRESHOLDS, "overlap threshold", "auc"),
        ("precision", "precision_curve", PRECISION_THRESHOLDS, "location error threshold (px)", "precision_20"),
    ):
        fig, ax = plt.subplots(figsize=(6, 4.5))
        for name, c in sorted(curves.items(), key=lambda kv: -kv[1][score]):
            ax.plot(xs, c[key], "-" if name.startswith("jaxsal") else "--", label=f"{name} [{c[score]:.3f}]")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("success rate" if kind == "success" else "precision")
        metric = "AUC" if kind == "success" else "P@20"
        ax.set_title(f"{kind} plots of OPE{' - ' + title if title else ''} ({metric} in legend)")
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right" if kind == "success" else "lower right")
        fig.tight_layout()
        path = out / f"{prefix}{kind}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def sweep_plots(rows: Sequence[Mapping], params: Sequence[str], out: str | Path, *, metric: str = "auc") -> list[Path]:
    """Mean ``metric`` against each swept parameter, one PNG per parameter.

    Args:
      rows: :func:`jaxsal.sweep.table` rows (``mean_<metric>`` and the parameter values).
      params: the swept parameter names.
      out: folder for ``sweep_<param>.png``.

    Every configuration is a dot; the line joins, for each value of the
    parameter, the best configuration with that value (the other parameters
    at their best), so a flat line means the parameter does not matter.
    """
    plt = pyplot()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    key = f"mean_{metric}"
    label = {"auc": "mean AUC", "precision_20": "mean P@20", "success_50": "mean success@0.5"}.get(metric, key)
    written = []
    for name in params:
        xs = np.asarray([r[name] for r in rows], np.float64)
        ys = np.asarray([r[key] for r in rows], np.float64)
        fig, ax = plt.subplots(figsize=(5, 3.8))
        ax.scatter(xs, ys, s=14, alpha=0.6, label="configurations")
        ux = np.unique(xs)
        if len(ux) < len(xs):  # a grid axis: best per value
            ax.plot(ux, [ys[xs == u].max() for u in ux], "-o", color="C1", ms=4, label="best per value")
        if len(ux) > 2 and ux.min() > 0 and ux.max() / ux.min() > 20:
            ax.set_xscale("log")
        best = int(np.argmax(ys))
        ax.scatter([xs[best]], [ys[best]], marker="*", s=120, color="C3", zorder=3, label=f"best {ys[best]:.3f}")
        ax.set_xlabel(name)
        ax.set_ylabel(label)
        ax.set_title(f"{label} against {name} ({len(rows)} configurations)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        path = out / f"sweep_{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written
