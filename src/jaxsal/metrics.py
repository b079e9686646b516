"""OTB one-pass evaluation (success / precision), summaries and result files.

The rules are those of the OTB toolkit (Wu, Lim, Yang, "Online Object
Tracking: A Benchmark", CVPR 2013 / TPAMI 2015, ``tracker_benchmark_v1.0``),
read from its MATLAB source as mirrored in
``HonglinChu/visual_tracker_benchmark`` @ f656b18 (``util/calcSeqErrRobust.m``,
``genPerfMat.m``, ``util/plotDrawSave.m``, ``perfPlot.m``) and
``zhangzheng0131/Tracker_Benchmark_tb100`` @ 7b46924
(``util/calcSeqErrRobust.m``, identical rules); ``calcRectInt.m`` as in the
toolkit copies found by code search. The OTB authors' later code,
``jwlim/tracker_benchmark`` @ 82d7e15 ``matlab/ComputeSuccessRates.m``, uses
the same overlap formula, ``overlap > threshold`` and ``0:0.05:1`` (but has
the invalid-GT rule commented out). Per sequence of ``T`` frames:

1. *Invalid predictions.* For frames ``i = 2..T``: if
   ``(isnan(r) | r(3)<=0 | r(4)<=0) & ~isnan(r_anno)`` holds, the prediction
   is replaced by the (already processed) previous one. MATLAB's ``if`` on a
   vector needs *all* four elements true, so this fires when the GT row has no
   NaN and the predicted box has ``w <= 0`` or ``h <= 0`` or is all-NaN; a box
   with only some NaN values is kept (and then scores as the formulas give).
   This is reproduced exactly (:func:`toolkit_frame_errors`).
2. *Frame 1* is the initialisation: ``rectMat(1,:) = rect_anno(1,:)``.
3. *Overlap* (``calcRectInt``): with ``right = x + w - 1``, ``top = y + h - 1``
   the intersection is ``max(0, min(right) - max(left) + 1) * (same in y)``
   and IoU ``= inter / (wA hA + wB hB - inter)``. The ``-1``/``+1`` cancel, so
   this is the ordinary continuous IoU of ``[x, x+w) x [y, y+h)``. MATLAB's
   ``min``/``max`` ignore NaN; we use ``np.fmin``/``np.fmax`` to match.
4. *Centre* ``= (x + (w-1)/2, y + (h-1)/2)``, error = Euclidean distance.
5. *Invalid GT frames*: ``idx = sum(rect_anno > 0, 2) == 4``, i.e. a GT row is
   valid only if **all four** of x, y, w, h are ``> 0`` (NaN compares false).
   Invalid frames get overlap ``-1`` (never ``> thr``: a failure in the success
   plot) and centre error ``-1`` (always ``<= thr``: a *success* in the
   precision plot). They stay in the denominator.
6. *Curves* (``genPerfMat.m``): ``success(t) = sum(overlap > t) / (T + eps)``
   for ``t`` in ``0:0.05:1`` (21 values as MATLAB's colon builds them: the
   first half ``a + k d``, the second ``b - (n-k) d``, so e.g. ``t[13]`` is
   ``0.6499999999999999`` where ``linspace`` gives ``0.65``; strict
   ``>``; ``success(1) = 0`` unless rounding in calcRectInt's ``+1``/``-1``
   lifts an IoU of identical fractional boxes 1 ulp above 1, as in MATLAB:
   the arithmetic is kept in the toolkit's order, not clipped);
   ``precision(t) = sum(err <= t) / (T + eps)`` for ``t = 0:50`` (51 values).
   ``T`` counts every evaluated frame, frame 1 and invalid frames included.
7. *Scores* (``plotDrawSave.m``): AUC = mean of the success curve; precision
   = curve at 20 px (``rankIdx = 21``). Over a set of sequences the curves are
   averaged per threshold (each sequence weighs the same), after dropping
   sequences whose curve sums to ``<= eps`` (``aa = aa(sum(aa,2) > eps, :)``;
   this cannot happen when frame 1's GT is valid). Attribute subsets are the
   sequences whose flag is ``> 0``; the toolkit skips plots of fewer than two
   sequences, we report every attribute with its count ``n``.

got10k's ``ExperimentOTB`` (``got-10k/toolkit`` @ 2b09e33,
``got10k/experiments/otb.py``, ``utils/metrics.py``) differs: no replacement of
invalid predictions, no invalid-GT rule (a NaN GT frame fails both curves),
IoU ``inter / (union + eps)`` clipped to [0, 1], thresholds
``np.linspace(0, 1, 21)``; it also sets frame 1 to the GT, uses strict ``>``
and ``<=``, and the same 21 / 51 bins. On ground truth with every value
``> 0`` and predictions with ``w, h > 0`` both give the same numbers except
where an IoU lies within a few ulps of a threshold
(``experiments/peers/run_peers.py`` cross-checks every result it scores).

Results on disk follow got10k's layout (also what Python OTB toolkits read;
the MATLAB toolkit itself loads ``.mat`` files):
``<results_dir>/<tracker>/<seq>.txt`` (one ``x,y,w,h`` line per frame,
``%.3f``, comma-separated) and ``<results_dir>/<tracker>/times/<seq>_time.txt``
(seconds per frame, ``%.8f``); :func:`write_report` writes JSON. Plain NumPy.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from jaxsal.datasets import read_attributes, read_groundtruth
from jaxsal.io import DataError, atomic_write_text, parse_table

__all__ = [
    "SUCCESS_THRESHOLDS", "PRECISION_THRESHOLDS", "OTB_ATTRIBUTES", "iou", "center_error",
    "toolkit_frame_errors", "success_curve", "precision_curve", "auc", "precision_at",
    "evaluate", "summarize", "read_attributes", "write_results", "read_results",
    "write_report", "read_report", "atomic_write_text",
]

_EPS = float(np.finfo(np.float64).eps)


def _matlab_colon(a: float, d: float, b: float) -> np.ndarray:
    """``a:d:b`` as MATLAB builds it: ``a + k d`` up to the middle, ``b - k d`` after."""
    n = int(round((b - a) / d))
    k = np.arange(n + 1, dtype=np.float64)
    v = np.where(k <= n / 2, a + k * d, b - (n - k) * d)
    if n % 2 == 0:
        v[n // 2] = (a + b) / 2
    return v


SUCCESS_THRESHOLDS = _matlab_colon(0.0, 0.05, 1.0)  # (21,) IoU thresholds 0:0.05:1
PRECISION_THRESHOLDS = np.arange(51, dtype=np.float64)  # (51,) pixels 0:50
OTB_ATTRIBUTES = ("IV", "OPR", "SV", "OCC", "DEF", "MB", "FM", "IPR", "OV", "BC", "LR")


def iou(a, b) -> np.ndarray:
    """OTB ``calcRectInt`` overlap of boxes ``(..., 4)`` ``x, y, w, h`` (broadcast).

    Equal to the continuous IoU for ``w, h > 0``. NaN-ignoring ``min``/``max``
    as in MATLAB; ``0/0`` (two empty boxes) gives NaN, as in the toolkit.

    Example:
        >>> float(iou([1, 1, 10, 10], [6, 1, 10, 10]))  # 50 / 150
        0.3333333333333333
    """
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    right_a, top_a = a[..., 0] + a[..., 2] - 1, a[..., 1] + a[..., 3] - 1
    right_b, top_b = b[..., 0] + b[..., 2] - 1, b[..., 1] + b[..., 3] - 1
    iw = np.fmax(0.0, np.fmin(right_a, right_b) - np.fmax(a[..., 0], b[..., 0]) + 1)
    ih = np.fmax(0.0, np.fmin(top_a, top_b) - np.fmax(a[..., 1], b[..., 1]) + 1)
    inter = iw * ih
    with np.errstate(invalid="ignore", divide="ignore"):
        return inter / (a[..., 2] * a[..., 3] + b[..., 2] * b[..., 3] - inter)


def center_error(a, b) -> np.ndarray:
    """Distance between OTB centres ``(x + (w-1)/2, y + (h-1)/2)``; ``(..., 4)`` -> ``(...)``."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    ca = a[..., :2] + (a[..., 2:] - 1) / 2
    cb = b[..., :2] + (b[..., 2:] - 1) / 2
    return np.sqrt(np.sum((ca - cb) ** 2, axis=-1))


def _check(pred, gt) -> tuple[np.ndarray, np.ndarray]:
    pred, gt = np.asarray(pred, np.float64), np.asarray(gt, np.float64)
    if gt.ndim != 2 or gt.shape[1] != 4 or gt.shape[0] == 0:
        raise ValueError(f"ground truth must be (T, 4) with T >= 1, got {gt.shape}")
    if pred.shape != gt.shape:
        raise ValueError(f"predictions {pred.shape} and ground truth {gt.shape} differ in shape")
    return pred, gt


def toolkit_frame_errors(pred, gt) -> dict[str, np.ndarray]:
    """Per-frame overlap and centre error exactly as ``calcSeqErrRobust.m``.

    Args:
        pred: ``(T, 4)`` predicted ``x, y, w, h`` (frame 1 is ignored).
        gt: ``(T, 4)`` ground truth.

    Returns:
        ``overlap`` and ``center_error`` ``(T,)`` (``-1`` on invalid GT frames),
        ``valid`` ``(T,)`` bool, ``replaced`` ``(T,)`` bool (prediction replaced
        by the previous one) and ``boxes`` ``(T, 4)`` (the boxes scored).
    """
    pred, gt = _check(pred, gt)
    bad = (np.isnan(pred) | (pred[:, 2:3] <= 0) | (pred[:, 3:4] <= 0)) & ~np.isnan(gt)
    replaced = np.all(bad, axis=1)
    replaced[0] = False
    # sequential "res(i,:) = res(i-1,:)" == carry the last kept row forward
    src = np.maximum.accumulate(np.where(replaced, 0, np.arange(len(pred))))
    boxes = pred[src].copy()
    boxes[0] = gt[0]
    with np.errstate(invalid="ignore"):
        valid = np.all(gt > 0, axis=1)
    overlap = -np.ones(len(gt))
    overlap[valid] = iou(boxes[valid], gt[valid])
    err = center_error(boxes, gt)
    err[~valid] = -1.0
    return {"overlap": overlap, "center_error": err, "valid": valid,
            "replaced": replaced, "boxes": boxes}


def _curve(values: np.ndarray, thresholds: np.ndarray, strict: bool) -> np.ndarray:
    v = values[:, None]
    hit = v > thresholds[None, :] if strict else v <= thresholds[None, :]
    return hit.sum(axis=0) / (len(values) + _EPS)


def success_curve(pred, gt) -> np.ndarray:
    """``(21,)`` fraction of the ``T`` frames with overlap ``>`` each of ``0:0.05:1``."""
    return _curve(toolkit_frame_errors(pred, gt)["overlap"], SUCCESS_THRESHOLDS, strict=True)


def precision_curve(pred, gt) -> np.ndarray:
    """``(51,)`` fraction of the ``T`` frames with centre error ``<=`` each of 0..50 px."""
    return _curve(toolkit_frame_errors(pred, gt)["center_error"], PRECISION_THRESHOLDS, strict=False)


def auc(curve) -> float:
    """Area under the success curve as OTB ranks it: the mean of the 21 values."""
    return float(np.mean(np.asarray(curve, np.float64)))


def precision_at(curve, pixels: int = 20) -> float:
    """Precision-curve value at an integer threshold in pixels (``curve[pixels]``)."""
    curve = np.asarray(curve, np.float64)
    if int(pixels) != pixels or not 0 <= pixels < len(curve):
        raise ValueError(f"pixels must be an integer in 0..{len(curve) - 1}, got {pixels}")
    return float(curve[int(pixels)])


def evaluate(pred, gt, times=None) -> dict:
    """Scores one sequence (OTB one-pass evaluation).

    Args:
        pred: ``(T, 4)`` predicted boxes. gt: ``(T, 4)`` ground truth.
        times: optional ``(T,)`` seconds per frame; ``times[0]`` is the
            initialisation and is excluded from the FPS figures.

    Returns:
        A JSON-ready dict: ``auc``, ``precision_20``, ``success_50`` (success at
        IoU > 0.5), ``success_curve`` (21), ``precision_curve`` (51),
        ``mean_iou`` / ``mean_center_error`` over valid GT frames, ``n_frames``,
        ``n_invalid_gt``, ``n_replaced``; with ``times`` also ``fps_median``
        (1 / median update time), ``fps_total`` (updates / total update time),
        ``init_time``.
    """
    e = toolkit_frame_errors(pred, gt)
    succ = _curve(e["overlap"], SUCCESS_THRESHOLDS, strict=True)
    prec = _curve(e["center_error"], PRECISION_THRESHOLDS, strict=False)
    v = e["valid"]
    out = {
        "auc": auc(succ), "precision_20": precision_at(prec, 20), "success_50": float(succ[10]),
        "mean_iou": float(np.mean(e["overlap"][v])) if v.any() else float("nan"),
        "mean_center_error": float(np.mean(e["center_error"][v])) if v.any() else float("nan"),
        "n_frames": int(len(v)), "n_invalid_gt": int((~v).sum()), "n_replaced": int(e["replaced"].sum()),
        "success_curve": succ.tolist(), "precision_curve": prec.tolist(),
    }
    if times is not None:
        t = np.asarray(times, np.float64).reshape(-1)
        if len(t) != len(v):
            raise ValueError(f"times has {len(t)} entries for {len(v)} frames")
        upd = t[1:]
        out["init_time"] = float(t[0])
        out["fps_median"] = float(1.0 / np.median(upd)) if len(upd) and np.median(upd) > 0 else float("nan")
        out["fps_total"] = float(len(upd) / upd.sum()) if len(upd) and upd.sum() > 0 else float("nan")
    return out


def _mean_curves(curves: np.ndarray) -> tuple[np.ndarray, int]:
    kept = curves[curves.sum(axis=1) > _EPS]
    return (kept.mean(axis=0) if len(kept) else np.full(curves.shape[1], np.nan)), len(kept)


def _group(per_sequence: Mapping[str, Mapping], names: list[str]) -> dict:
    succ, n_s = _mean_curves(np.array([per_sequence[n]["success_curve"] for n in names], np.float64))
    prec, n_p = _mean_curves(np.array([per_sequence[n]["precision_curve"] for n in names], np.float64))
    out = {"n": len(names), "sequences": list(names), "auc": auc(succ),
           "precision_20": precision_at(prec, 20), "success_50": float(succ[10]),
           "success_curve": succ.tolist(), "precision_curve": prec.tolist()}
    if n_s != len(names) or n_p != len(names):
        out["n_dropped_all_zero"] = {"success": len(names) - n_s, "precision": len(names) - n_p}
    if all("fps_median" in per_sequence[n] for n in names):
        out["fps_median"] = float(np.mean([per_sequence[n]["fps_median"] for n in names]))
    if all("fps_total" in per_sequence[n] for n in names):
        frames = sum(per_sequence[n]["n_frames"] - 1 for n in names)
        secs = sum((per_sequence[n]["n_frames"] - 1) / per_sequence[n]["fps_total"] for n in names)
        out["fps_total"] = float(frames / secs) if secs > 0 else float("nan")
    return out


def summarize(per_sequence: Mapping[str, Mapping], attributes: Mapping[str, list[str]] | None = None) -> dict:
    """Mean and per-attribute summaries of :func:`evaluate` outputs.

    Curves are averaged over sequences per threshold (toolkit rule 7), then
    AUC / P@20 are read off the mean curves (= the mean of per-sequence AUCs).
    ``fps_median`` is the mean of the per-sequence values (as got10k averages
    speeds); ``fps_total`` pools all update frames and all update time.

    Args:
        per_sequence: ``{name: evaluate(...)}``.
        attributes: ``{name: [codes]}`` (e.g. :func:`read_attributes`); names
            missing from it have no attributes.

    Returns:
        ``{"mean": {...}, "per_attribute": {code: {...}}, "per_sequence": {...}}``;
        each group has ``n``, ``sequences``, ``auc``, ``precision_20``,
        ``success_50`` and the mean curves.
    """
    names = sorted(per_sequence)
    if not names:
        raise ValueError("summarize needs at least one sequence")
    out = {"mean": _group(per_sequence, names), "per_attribute": {},
           "per_sequence": {n: dict(per_sequence[n]) for n in names}}
    attributes = attributes or {}
    codes = [c for c in OTB_ATTRIBUTES if any(c in attributes.get(n, ()) for n in names)]
    codes += sorted({c for n in names for c in attributes.get(n, ())} - set(codes))
    for c in codes:
        out["per_attribute"][c] = _group(per_sequence, [n for n in names if c in attributes.get(n, ())])
    return out


# ----------------------------------------------------------------- files
def _result_paths(results_dir, tracker: str, seq_name: str) -> tuple[Path, Path]:
    base = Path(results_dir) / tracker
    return base / f"{seq_name}.txt", base / "times" / f"{seq_name}_time.txt"


def write_results(results_dir, tracker: str, seq_name: str, boxes, times=None) -> Path:
    """Writes ``<results_dir>/<tracker>/<seq>.txt`` (and ``times/<seq>_time.txt``) atomically.

    Args:
        boxes: ``(T, 4)`` ``x, y, w, h``, written ``%.3f`` comma-separated.
        times: optional ``(T,)`` seconds per frame, written ``%.8f``.

    Returns:
        The path of the box file.
    """
    boxes = np.asarray(boxes, np.float64)
    if boxes.ndim != 2 or boxes.shape[1] != 4:
        raise ValueError(f"boxes must be (T, 4), got {boxes.shape}")
    box_path, time_path = _result_paths(results_dir, tracker, seq_name)
    atomic_write_text(box_path, "".join(",".join(f"{v:.3f}" for v in row) + "\n" for row in boxes))
    if times is not None:
        t = np.asarray(times, np.float64).reshape(-1)
        if len(t) != len(boxes):
            raise ValueError(f"times has {len(t)} entries for {len(boxes)} boxes")
        atomic_write_text(time_path, "".join(f"{v:.8f}\n" for v in t))
    return box_path


def read_results(results_dir, tracker: str, seq_name: str) -> tuple[np.ndarray, np.ndarray | None]:
    """Reads what :func:`write_results` wrote: ``(boxes (T, 4), times (T,) or None)``."""
    box_path, time_path = _result_paths(results_dir, tracker, seq_name)
    boxes = read_groundtruth(box_path)
    times = parse_table(time_path, (1,))[:, 0] if time_path.is_file() else None
    if times is not None and len(times) != len(boxes):
        raise DataError(f"{time_path}: {len(times)} times for {len(boxes)} boxes in {box_path.name}")
    return boxes, times


def _jsonable(x):
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple, np.ndarray)):
        return [_jsonable(v) for v in (x.tolist() if isinstance(x, np.ndarray) else x)]
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer, int)):
        return int(x)
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, Path):
        return str(x)
    return x


def write_report(path, report: Mapping) -> Path:
    """Writes ``report`` as indented JSON atomically; NaN/inf become ``null``."""
    path = Path(path)
    atomic_write_text(path, json.dumps(_jsonable(report), indent=1, allow_nan=False) + "\n")
    return path


def read_report(path) -> dict:
    """Reads a JSON report (``DataError`` naming the file and line if malformed)."""
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DataError(f"{path}: file not found") from None
    except json.JSONDecodeError as e:
        raise DataError(f"{path}:{e.lineno}:{e.colno}: invalid JSON ({e.msg})") from None
