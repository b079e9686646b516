"""A sweep's tables: one row per configuration, best first, as CSV and JSON."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from jaxsal import metrics
from jaxsal.io import atomic_write_text

__all__ = ["METRICS", "table", "write_tables"]

METRICS = ("auc", "precision_20", "success_50")


def table(result, configs: Sequence[Mapping[str, float]], *, metric: str = "auc") -> list[dict]:
    """One row per configuration, best first: its index, id, swept values, mean
    AUC / P@20 / success@0.5 over the sequences and the per-sequence ``metric``."""
    if metric not in METRICS:
        raise ValueError(f"metric must be auc, precision_20 or success_50, got {metric!r}")
    rows = []
    for p, cfg in enumerate(configs):
        row = {"rank": 0, "config": p, "id": result.ids[p], **{k: float(v) for k, v in cfg.items()},
               "mean_auc": float(np.mean(result.auc[p])), "mean_precision_20": float(np.mean(result.precision_20[p])),
               "mean_success_50": float(np.mean(result.success_50[p]))}
        row.update({f"{metric}:{name}": float(getattr(result, metric)[p, s]) for s, name in enumerate(result.sequences)})
        rows.append(row)
    rows.sort(key=lambda r: (-r[f"mean_{metric}"], r["config"]))
    for i, r in enumerate(rows):
        r["rank"] = i + 1
    return rows


def write_tables(out: str | Path, rows: Sequence[Mapping], extra: Mapping) -> tuple[Path, Path]:
    """Write ``rows`` (from :func:`table`) as ``out/results.csv`` and, with
    ``extra`` (the sweep's settings, skipped configurations, timings) and the
    best row, ``out/results.json``; both atomically."""
    import csv
    import io

    out = Path(out)
    buf = io.StringIO()
    fields = list(dict.fromkeys(k for r in rows for k in r))
    w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    csv_path = atomic_write_text(out / "results.csv", buf.getvalue())
    doc = {**extra, "best": rows[0] if rows else None, "configurations": list(rows)}
    json_path = metrics.write_report(out / "results.json", doc)
    return csv_path, json_path
