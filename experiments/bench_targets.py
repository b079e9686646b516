"""Several targets in one video (issue 11): K targets in one compiled call against K separate runs.

``jaxsal.track`` with ``(K, 4)`` start boxes vmaps the kernel's ``init`` /
``scan`` over targets and computes each frame's features (bin map, saliency
maps) once for all of them. OpenCV's ``MultiTracker`` (legacy) runs its K
trackers one after another, i.e. the cost of K separate runs; here the
baseline is K separate ``jaxsal.track`` calls on the same frames, and the
check is that the boxes agree (the same per-target keys give the same
boxes, to float round-off).

Timing, per DESIGN.md: whole ``track`` calls after a warm-up call (compile
apart), the median of ``--repeats`` calls, on DragonBaby (640x360, 113
frames) with the default preset at N = 256; the K start boxes are the ground
truth box shifted by a few pixels (``K = 1, 4, 16``).

    /work/main/.venv/bin/python experiments/bench_targets.py [--repeats 3] [--ks 1 4 16]

Writes experiments/results/bench_targets.{md,json}.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import _machine  # experiments/_machine.py: the CPU and its ISA
import jax
import numpy as np

import jaxsal
from jaxsal import datasets

HERE = Path(__file__).resolve().parent
DATA = HERE.parent.parent / "shared" / "data" / "otb"


def start_boxes(box: np.ndarray, k: int, hw) -> np.ndarray:
    """``k`` OTB boxes: ``box`` shifted on a small spiral (inside the frame)."""
    h, w = hw
    out = []
    for i in range(k):
        ang, r = 2.4 * i, 3.0 * np.sqrt(i)
        b = box.astype(np.float64).copy()
        b[0] = np.clip(b[0] + r * np.cos(ang), 1, w - b[2])
        b[1] = np.clip(b[1] + r * np.sin(ang), 1, h - b[3])
        out.append(b)
    return np.asarray(out, np.float32)


def timed(fn, repeats: int) -> tuple[float, list[float], object]:
    t0 = time.perf_counter()
    out = fn()
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return first, times, out


def machine() -> dict:
    cpu = _machine.cpu()
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=HERE, capture_output=True, text=True, check=False).stdout.strip()
    except OSError:
        rev = "unknown"
    return {"date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "machine": f"{cpu}, {os.cpu_count()} CPUs ({platform.platform()})", "python": platform.python_version(),
            "jax": jax.__version__, "backend": jax.default_backend(), "jaxsal": jaxsal.__version__, "source": rev,
            "load_start": [round(x, 2) for x in os.getloadavg()]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequence", default="DragonBaby")
    ap.add_argument("--mode", default="full")
    ap.add_argument("--particles", type=int, default=256)
    ap.add_argument("--ks", type=int, nargs="+", default=[1, 4, 16])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=HERE / "results" / "bench_targets")
    args = ap.parse_args(argv)

    seq = datasets.load_sequence(DATA / args.sequence)
    frames = datasets.load_frames(seq)
    hw = frames.shape[1:3]
    config, params = jaxsal.preset(args.mode, n_particles=args.particles)
    key = jax.random.key(0)
    res = {**machine(), "sequence": seq.name, "size": f"{hw[1]}x{hw[0]}", "frames": int(frames.shape[0]), "mode": args.mode,
           "particles": args.particles, "repeats": args.repeats, "rows": []}
    for k in args.ks:
        boxes = start_boxes(np.asarray(seq.init_box), k, hw)
        together = lambda boxes=boxes: jaxsal.track(key, config, params, frames, boxes)[1].box
        c1, t1, box_together = timed(together, args.repeats)
        # K separate runs with the keys track gives each target (fold_in(key, k)), so the boxes must agree.
        keys = jaxsal.tracker.target_keys(key, k)
        separate = lambda boxes=boxes, keys=keys, k=k: [jaxsal.track(keys[i], config, params, frames, boxes[i])[1].box for i in range(k)]
        c2, t2, box_separate = timed(separate, args.repeats)
        box_separate = np.stack(box_separate)  # (K, T, 4) like track's
        diff = float(np.max(np.abs(np.asarray(box_together) - box_separate)))
        med1, med2 = float(np.median(t1)), float(np.median(t2))
        row = {"targets": k, "together_s": med1, "separate_s": med2, "together_first_s": c1, "separate_first_s": c2,
               "target_frames_per_s_together": k * frames.shape[0] / med1, "target_frames_per_s_separate": k * frames.shape[0] / med2,
               "speedup": med2 / med1, "max_box_diff_px": diff, "times_together": t1, "times_separate": t2}
        res["rows"].append(row)
        print(f"K={k}: together {med1:.2f} s, separate {med2:.2f} s, {med2 / med1:.2f}x, max box diff {diff:.3g} px", flush=True)
    res["load_end"] = [round(x, 2) for x in os.getloadavg()]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps(res, indent=1))
    lines = ["# Several targets per frame: one compiled call vs separate runs (issue 11)", "",
             f"`python experiments/bench_targets.py` — {res['date']}, {res['machine']}; Python {res['python']}, JAX {res['jax']} "
             f"({res['backend']}), jaxsal {res['jaxsal']} ({res['source']}); load average {res['load_start']} at the start, "
             f"{res['load_end']} at the end.", "",
             f"{seq.name} {res['size']}, {res['frames']} frames, preset `{args.mode}`, N = {args.particles}. Whole `jaxsal.track` calls, "
             f"median of {args.repeats} after a warm-up call (first call = compile + run). *together*: one call with `(K, 4)` start boxes "
             "(vmap over targets, features once per frame); *separate*: K calls with one box each and the same per-target keys "
             "(what OpenCV's MultiTracker does: its trackers one after another).", "",
             "| K | together s | separate s | separate / together | target-frames/s together | target-frames/s separate | first call together s | first call separate s | max box difference px |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in res["rows"]:
        lines.append(f"| {r['targets']} | {r['together_s']:.2f} | {r['separate_s']:.2f} | {r['speedup']:.2f}x | "
                     f"{r['target_frames_per_s_together']:.0f} | {r['target_frames_per_s_separate']:.0f} | {r['together_first_s']:.1f} | "
                     f"{r['separate_first_s']:.1f} | {r['max_box_diff_px']:.3g} |")
    args.out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print(args.out.with_suffix(".md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
