"""Run OpenCV's KCF, CSRT, MIL and MedianFlow on every target, score with jaxsal.

Run with the peers venv (see README.md beside this file)::

    experiments/peers/.venv/bin/python experiments/peers/run_peers.py

Frames come from :func:`jaxsal.datasets.load_frames` (decoded once, cached) and
are converted to BGR before any timing. Only ``tracker.update`` is timed
(``time.perf_counter``); ``times[0]`` in each times file is ``tracker.init``.
Boxes are OTB 1-based ``x, y, w, h``: OpenCV gets ``x - 1, y - 1`` (rounded to
integers for the new-API ``cv::Rect`` trackers KCF, CSRT, MIL; float for the
legacy ``Rect2d`` MedianFlow) and its output is shifted back by ``+1``.

When ``update`` returns ``ok == False`` the result files hold the **last box
returned with ok == True** (the initial box if none yet); the box OpenCV
returned on those frames is recorded in the reports (in OpenCV 5.1 it was
``(0, 0, 0, 0)`` each time). Scored by the OTB toolkit's rules this is what
they would do anyway (a ``w <= 0`` box is replaced by the previous one); the
table also gives AUC / P@20 with those frames counted as misses.

Writes ``<out>/<Tracker>/<seq>.txt``, ``<out>/<Tracker>/times/<seq>_time.txt``,
``<out>/<Tracker>/report.json``, and ``peers.json`` / ``peers.md`` beside ``<out>``.
``--include DIR`` adds an existing results folder (``DIR/<seq>.txt`` + times,
e.g. jaxsal's) to the same table, scored the same way.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "src"))  # this working tree's jaxsal, installed or not

from jaxsal import datasets, metrics  # noqa: E402

TRACKERS = {
    "KCF": (lambda: cv2.TrackerKCF_create(), True),
    "CSRT": (lambda: cv2.TrackerCSRT_create(), True),
    "MIL": (lambda: cv2.TrackerMIL_create(), True),
    "MedianFlow": (lambda: cv2.legacy.TrackerMedianFlow_create(), False),
}


def run_one(make, int_rect: bool, frames_bgr: list[np.ndarray], init_box: np.ndarray):
    """Tracks one sequence. Returns boxes (T,4) 1-based, times (T,), failure info."""
    t = len(frames_bgr)
    x, y, w, h = init_box
    rect = (x - 1, y - 1, w, h)
    if int_rect:
        rect = tuple(int(round(v)) for v in rect)
    tracker = make()
    t0 = time.perf_counter()
    tracker.init(frames_bgr[0], rect)
    times = [time.perf_counter() - t0]
    cpu = []
    boxes = np.empty((t, 4))
    boxes[0] = init_box
    last = np.asarray(init_box, float)
    fail_frames, fail_boxes = [], []
    for i in range(1, t):
        c0, t0 = time.process_time(), time.perf_counter()
        ok, out = tracker.update(frames_bgr[i])
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        out = np.asarray(out, float)
        if ok:
            last = out + [1, 1, 0, 0]
        else:
            fail_frames.append(i + 1)
            fail_boxes.append(out.tolist())
        boxes[i] = last
    return boxes, np.asarray(times), np.asarray(cpu), fail_frames, fail_boxes


def failure_summary(fail_boxes: list[list[float]]) -> dict:
    zeros = sum(1 for b in fail_boxes if not any(b))
    others = [b for b in fail_boxes if any(b)]
    return {"n": len(fail_boxes), "opencv_returned_zeros": zeros,
            "opencv_returned_other": len(others), "other_examples": others[:3]}


def fail_as_miss(boxes: np.ndarray, fail_frames: list[int]) -> np.ndarray:
    """Boxes with ok == False frames moved far away (IoU 0, huge centre error)."""
    b = boxes.copy()
    for f in fail_frames:
        b[f - 1, :2] = -1e6
    return b


def score(name, seqs, boxes_by_seq, times_by_seq, fails_by_seq, attrs):
    per_seq = {}
    for s in seqs:
        r = metrics.evaluate(boxes_by_seq[s.name], s.groundtruth, times=times_by_seq.get(s.name))
        ff, fb = fails_by_seq.get(s.name, ([], []))
        r["ok_false"] = failure_summary(fb) if fb or s.name in fails_by_seq else None
        if ff:
            r["ok_false_frames"] = ff
            miss = metrics.evaluate(fail_as_miss(boxes_by_seq[s.name], ff), s.groundtruth)
            r["auc_fail_as_miss"], r["precision_20_fail_as_miss"] = miss["auc"], miss["precision_20"]
        elif s.name in fails_by_seq:
            r["auc_fail_as_miss"], r["precision_20_fail_as_miss"] = r["auc"], r["precision_20"]
        g_auc, g_p20 = got10k_scores(boxes_by_seq[s.name], s.groundtruth)
        r["got10k_abs_diff"] = max(abs(g_auc - r["auc"]), abs(g_p20 - r["precision_20"]))
        per_seq[s.name] = r
    return metrics.summarize(per_seq, attrs)


def got10k_scores(boxes: np.ndarray, gt: np.ndarray) -> tuple[float, float]:
    """AUC and P@20 by got10k's ExperimentOTB formulas, as an independent cross-check."""
    b = boxes.copy()
    b[0] = gt[0]
    x1, y1 = np.maximum(b[:, 0], gt[:, 0]), np.maximum(b[:, 1], gt[:, 1])
    x2 = np.minimum(b[:, 0] + b[:, 2], gt[:, 0] + gt[:, 2])
    y2 = np.minimum(b[:, 1] + b[:, 3], gt[:, 1] + gt[:, 3])
    inter = np.maximum(x2 - x1, 0) * np.maximum(y2 - y1, 0)
    ious = np.clip(inter / (b[:, 2] * b[:, 3] + gt[:, 2] * gt[:, 3] - inter + np.finfo(float).eps), 0, 1)
    ce = np.sqrt((((b[:, :2] + (b[:, 2:] - 1) / 2) - (gt[:, :2] + (gt[:, 2:] - 1) / 2)) ** 2).sum(axis=1))
    succ = (ious[:, None] > np.linspace(0, 1, 21)[None]).mean(axis=0)
    prec = (ce[:, None] <= np.arange(51)[None]).mean(axis=0)
    return float(succ.mean()), float(prec[20])


def machine() -> dict:
    return {"date_utc": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M"),
            "platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(), "python": platform.python_version(),
            "opencv": cv2.__version__, "opencv_threads": cv2.getNumThreads(), "numpy": np.__version__,
            "load_average_1_5_15": [round(v, 2) for v in os.getloadavg()]}


def _f(v, fmt="{:.3f}"):
    return "n/a" if v is None or (isinstance(v, float) and not np.isfinite(v)) else fmt.format(v)


def write_table(path: Path, report: dict) -> None:
    m = report["machine"]
    lines = ["# OpenCV peer trackers on the OTB-style sequences", "",
             f"Generated by `experiments/peers/run_peers.py` on {m['date_utc']} UTC: {m['processor']}, "
             f"{m['cpu_count']} CPUs, Python {m['python']}, OpenCV {m['opencv']} "
             f"(contrib, {m['opencv_threads']} threads), NumPy {m['numpy']}; load average at the end "
             f"{m['load_average_1_5_15']}, at the start {m.get('load_average_at_start', 'n/a')} (a shared "
             "machine: wall-clock FPS is indicative, not a clean benchmark; *CPU FPS* = frames / process "
             "CPU time of `update()`, all threads, is less sensitive to other load).", "",
             "Scores: OTB one-pass evaluation by `jaxsal.metrics` (toolkit rules; AUC = mean of the "
             "21-point success curve, P@20 = precision at 20 px). FPS: `update()` only, frames "
             "pre-decoded; *median* = 1 / median per-frame time, *total* = frames / summed time "
             "(frame 1, the init, excluded). When OpenCV returned `ok == False`, the last box it "
             "returned with `ok == True` is used (the result files hold it); *miss* columns count "
             "those frames as misses instead. Cross-check: got10k's ExperimentOTB formulas on the same "
             f"boxes differ by at most {report['got10k_max_abs_diff']:.1e} in any per-sequence AUC or P@20.", "",
             "## Mean over sequences", "",
             "| Tracker | AUC | P@20 | AUC (miss) | P@20 (miss) | FPS median | FPS total | CPU FPS | frames ok==False | box OpenCV returned then |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, rep in report["trackers"].items():
        mean, ps = rep["mean"], rep["per_sequence"]
        nf = [r["ok_false"] for r in ps.values() if r.get("ok_false") is not None]
        total = sum(r["n_frames"] - 1 for r in ps.values())
        n_fail = sum(x["n"] for x in nf)
        zeros = sum(x["opencv_returned_zeros"] for x in nf)
        miss_auc = [r["auc_fail_as_miss"] for r in ps.values() if "auc_fail_as_miss" in r]
        miss_p = [r["precision_20_fail_as_miss"] for r in ps.values() if "precision_20_fail_as_miss" in r]
        what = "n/a" if not nf else (f"(0,0,0,0) in {zeros}/{n_fail}" if n_fail else "-")
        lines.append(f"| {name} | {_f(mean['auc'])} | {_f(mean['precision_20'])} | "
                     f"{_f(np.mean(miss_auc) if miss_auc else None)} | {_f(np.mean(miss_p) if miss_p else None)} | "
                     f"{_f(mean.get('fps_median'), '{:.1f}')} | {_f(mean.get('fps_total'), '{:.1f}')} | "
                     f"{_f(mean.get('cpu_fps_total'), '{:.1f}')} | "
                     f"{f'{n_fail} / {total}' if nf else 'n/a'} | {what} |")
    lines += ["", "## Per sequence", "",
              "| Sequence | Frames | Tracker | AUC | P@20 | AUC (miss) | FPS median | FPS total | ok==False frames (first) |",
              "|---|---|---|---|---|---|---|---|---|"]
    names = sorted(next(iter(report["trackers"].values()))["per_sequence"])
    for seq in names:
        for name, rep in report["trackers"].items():
            r = rep["per_sequence"][seq]
            ff = r.get("ok_false_frames", [])
            fails = "n/a" if r.get("ok_false") is None else (f"{len(ff)} (from {ff[0]})" if ff else "0")
            lines.append(f"| {seq} | {r['n_frames']} | {name} | {_f(r['auc'])} | {_f(r['precision_20'])} | "
                         f"{_f(r.get('auc_fail_as_miss'))} | {_f(r.get('fps_median'), '{:.1f}')} | "
                         f"{_f(r.get('fps_total'), '{:.1f}')} | {fails} |")
    attrs = sorted({a for rep in report["trackers"].values() for a in rep["per_attribute"]},
                   key=lambda a: (metrics.OTB_ATTRIBUTES + (a,)).index(a))
    if attrs:
        lines += ["", "## AUC per OTB attribute (n = sequences with the attribute)", "",
                  "| Tracker | " + " | ".join(attrs) + " |", "|---|" + "---|" * len(attrs)]
        for name, rep in report["trackers"].items():
            pa = rep["per_attribute"]
            lines.append(f"| {name} | " + " | ".join(
                f"{_f(pa[a]['auc'])} (n={pa[a]['n']})" if a in pa else "n/a" for a in attrs) + " |")
    path.write_text("\n".join(lines) + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data" / "otb")
    ap.add_argument("--out", type=Path, default=ROOT / "experiments" / "results" / "peers")
    ap.add_argument("--trackers", default=",".join(TRACKERS))
    ap.add_argument("--sequences", default="", help="comma-separated target names (default: all)")
    ap.add_argument("--include", type=Path, action="append", default=[],
                    help="an existing results/<tracker> folder to score into the same table")
    ap.add_argument("--cache-dir", type=Path, default=None)
    args = ap.parse_args(argv)

    seqs = datasets.list_sequences(args.data)
    if args.sequences:
        want = set(args.sequences.split(","))
        seqs = [s for s in seqs if s.name in want]
    attrs = {s.name: list(s.attributes) for s in seqs}
    names = [n for n in args.trackers.split(",") if n]
    bad = [n for n in names if n not in TRACKERS]
    if bad:
        ap.error(f"unknown trackers {bad}; choose from {list(TRACKERS)}")
    boxes = {n: {} for n in names}
    times = {n: {} for n in names}
    fails = {n: {} for n in names}
    cpu = {n: {} for n in names}
    load_start = [round(v, 2) for v in os.getloadavg()]
    for s in seqs:
        frames = datasets.load_frames(s, cache_dir=args.cache_dir)
        bgr = [np.ascontiguousarray(f[..., ::-1]) for f in frames]
        for n in names:
            make, int_rect = TRACKERS[n]
            b, t, c, ff, fb = run_one(make, int_rect, bgr, s.init_box)
            boxes[n][s.name], times[n][s.name], fails[n][s.name] = b, t, (ff, fb)
            cpu[n][s.name] = c
            metrics.write_results(args.out, n, s.name, b, t)
            print(f"{s.name:28s} {n:10s} {s.num_frames:4d} frames  ok==False {len(ff):4d}  "
                  f"median update {1e3 * np.median(t[1:]):7.2f} ms", flush=True)
    report = {"machine": {**machine(), "load_average_at_start": load_start}, "data": str(args.data),
              "trackers": {}}
    for n in names:
        rep = score(n, seqs, boxes[n], times[n], fails[n], attrs)
        for q, c in cpu[n].items():
            rep["per_sequence"][q]["cpu_fps_median"] = float(1 / np.median(c)) if np.median(c) > 0 else None
        cs = np.concatenate(list(cpu[n].values()))
        rep["mean"]["cpu_fps_total"] = float(len(cs) / cs.sum()) if cs.sum() > 0 else None
        metrics.write_report(args.out / n / "report.json", rep)
        report["trackers"][n] = rep
    for d in args.include:
        b, t = {}, {}
        for s in seqs:
            b[s.name], t[s.name] = metrics.read_results(d.parent, d.name, s.name)
        t = {k: v for k, v in t.items() if v is not None}
        report["trackers"][d.name] = score(d.name, seqs, b, t, {}, attrs)
    report["got10k_max_abs_diff"] = max(r["got10k_abs_diff"] for rep in report["trackers"].values()
                                        for r in rep["per_sequence"].values())
    slim = {"machine": report["machine"], "data": report["data"],
            "got10k_max_abs_diff": report["got10k_max_abs_diff"], "trackers": {
        n: {"mean": {k: v for k, v in rep["mean"].items() if not k.endswith("curve")},
            "per_attribute": {a: {k: v for k, v in g.items() if not k.endswith("curve")}
                              for a, g in rep["per_attribute"].items()},
            "per_sequence": {q: {k: v for k, v in r.items() if not k.endswith("curve") and k != "ok_false_frames"}
                             for q, r in rep["per_sequence"].items()},
            "mean_success_curve": rep["mean"]["success_curve"],
            "mean_precision_curve": rep["mean"]["precision_curve"]}
        for n, rep in report["trackers"].items()}}
    metrics.write_report(args.out.parent / "peers.json", slim)
    write_table(args.out.parent / "peers.md", report)
    print(f"wrote {args.out.parent / 'peers.md'} and {args.out.parent / 'peers.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
