"""Does a cheaper colour map lose accuracy? ``full`` with ``color_long_side`` vs full resolution (issue 15).

The colour bin map (and the template's intensity) are computed at full
resolution by default; on 1280x720 footage that is most of a frame's cost
(experiments/results/profile_step.md). ``color_long_side = L`` box-downsamples
the frame to long side ``L`` first; frames no longer than ``L`` are unchanged,
so only the targets whose frames are larger can change. This runs ``full`` at
its preset parameters (no tuning: the knob is a speed knob, judged by the
issue's rule "mean AUC within 0.005") on exactly those targets of
``../shared/data/otb``, 3 seeds, both ways, and reports the per-target AUC,
the change of the 19-target mean, and the FPS of each.

The full-resolution runs are also compared with the ablation's stored runs
(experiments/results/ablation_runs, same preset, same seeds) to show the
library still gives the same boxes as when the ablation was measured.

    /work/main/.venv/bin/python experiments/speed_knob.py [--long-side 640]

Writes experiments/results/speed_knob.{md,json}.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np

from jaxsal import datasets, metrics, presets
from jaxsal.runner import run_sequence
from jaxsal.saliency import working_factor

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
OUT = HERE / "results"
RUNS = OUT / "ablation_runs" / "full"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "otb"))
    ap.add_argument("--long-side", type=int, default=640)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    a = ap.parse_args(argv)
    seqs = datasets.list_sequences(a.data)
    big = []
    for s in seqs:
        h, w = datasets.decode_image(s.frame_paths[0]).shape[:2]
        if working_factor(h, w, a.long_side) > 1:
            big.append((s, (h, w)))
    base_cfg, prm = presets.preset("full")
    cheap_cfg = base_cfg.replace(color_long_side=a.long_side)
    load0 = os.getloadavg()
    rows, same_as_stored, compared = [], 0, 0
    for s, hw in big:
        row = dict(sequence=s.name, size=f"{hw[1]}x{hw[0]}", frames=s.num_frames)
        for tag, cfg in (("full", base_cfg), ("cheap", cheap_cfg)):
            aucs, fps = [], []
            for seed in a.seeds:
                res = run_sequence(jax.random.key(seed), cfg, prm, s, s.init_box)
                aucs.append(metrics.evaluate(res.boxes, s.groundtruth, res.frame_times)["auc"])
                fps.append(res.fps)
                if tag == "full":
                    stored = sorted(RUNS.glob(f"{s.name}-seed{seed}-*.npz"))
                    if stored:
                        compared += 1
                        same_as_stored += int(np.array_equal(np.load(stored[-1])["boxes"], res.boxes))
            row[tag] = dict(auc=aucs, fps=fps)
            print(f"{s.name:28s} {tag:5s} AUC {np.mean(aucs):.3f} {np.round(aucs, 3)}  FPS {np.median(fps):.0f}", flush=True)
        rows.append(row)
    n_all = len(seqs)
    delta = sum(np.mean(r["cheap"]["auc"]) - np.mean(r["full"]["auc"]) for r in rows) / n_all
    rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    res = dict(date=datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"), git=rev, python=platform.python_version(),
               jax=jax.__version__, load_start=load0, load_end=os.getloadavg(), long_side=a.long_side, seeds=a.seeds,
               n_targets=n_all, rows=rows, mean_delta_all_targets=delta, stored_compared=compared, stored_identical=same_as_stored)
    (OUT / "speed_knob.json").write_text(json.dumps(res, indent=1))
    lines = [
        f"# `full` with `color_long_side = {a.long_side}` vs full resolution (issue 15)", "",
        "Reproduce: `/work/main/.venv/bin/python experiments/speed_knob.py`", "",
        f"{res['date']}, source {rev}, Python {res['python']}, JAX {res['jax']}; load {[round(v, 2) for v in load0]} -> "
        f"{[round(v, 2) for v in res['load_end']]} (2 cores). Preset `full` at its parameters, seeds {a.seeds}; only the "
        f"targets whose frames are longer than {a.long_side} px can change (the others' colour map is the same).", "",
        "| target | size | frames | AUC full res (3 seeds) | AUC cheap | change | FPS full res | FPS cheap |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        f, c = r["full"], r["cheap"]
        lines.append(f"| {r['sequence']} | {r['size']} | {r['frames']} | {np.mean(f['auc']):.3f} | {np.mean(c['auc']):.3f} | "
                     f"{np.mean(c['auc']) - np.mean(f['auc']):+.3f} | {np.median(f['fps']):.0f} | {np.median(c['fps']):.0f} |")
    lines += ["", f"Change of the mean AUC over all {n_all} targets: **{delta:+.4f}** (the issue's bar: within 0.005).", "",
              f"Full-resolution runs identical to the ablation's stored runs: {same_as_stored} of {compared}.", ""]
    (OUT / "speed_knob.md").write_text("\n".join(lines))
    print("\n".join(lines[-4:]))


if __name__ == "__main__":
    sys.exit(main())
