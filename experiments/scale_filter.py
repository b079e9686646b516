"""Does a discriminative scale filter (DSST) help the default tracker? ``full`` with ``dsst_scales`` off / on.

The default ``full`` keeps a nearly fixed box size (its cross-validated
``sigma_scale`` is ~0.003) and loses most to OpenCV CSRT where the target
changes size (Car4, the UAV and DTB targets: experiments/results/ablation.md);
the explicit scale search, which rescores the estimate at a few scales with
the position cues, drifts and costs AUC (scale_search.md). CSRT estimates
scale as DSST does, with a one-dimensional correlation filter over scales of
gradient features (:mod:`jaxsal.scale_filter`). This runs ``full`` at its
preset parameters on every target of ``../shared/data/otb`` with the filter
off (the preset) and on at DSST's published settings (33 scales of step 1.02,
learning rate 0.025, label width sqrt(33)/4 steps, regularisation 0.01, the
library's defaults: nothing tuned here), moving the estimate the whole way
to the filter's peak (``scale_rate`` 1, as DSST) or half way (0.5), 3
tracker seeds each; it reports per target and overall the mean AUC over
seeds, the seed spread and the cross-validated choice among the variants
(the 5 folds of sequences of the preset's selection, fold seed 0: per fold
the variant with the best mean AUC on the other folds, scored on the
held-out fold).

    /work/main/.venv/bin/python experiments/scale_filter.py [--seeds 0 1 2]

Writes experiments/results/scale_filter.{md,json}.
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
from _variants import better_worse, seed_span

from jaxsal import datasets, metrics, presets
from jaxsal.runner import run_sequence
from jaxsal.sweep import cross_validate

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
OUT = HERE / "results"

# (label, TrackerConfig overrides, TrackerParams overrides); the first is the preset.
VARIANTS = [
    ("off (the preset)", {}, {}),
    ("DSST 33 x 1.02, scale_rate 1", {"dsst_scales": 33, "dsst_step": 1.02}, {"scale_rate": 1.0}),
    ("DSST 33 x 1.02, scale_rate 0.5", {"dsst_scales": 33, "dsst_step": 1.02}, {"scale_rate": 0.5}),
]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "otb"))
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--out", type=Path, default=OUT / "scale_filter")
    a = ap.parse_args(argv)
    seqs = datasets.list_sequences(a.data)
    names = [s.name for s in seqs]
    base, prm = presets.preset("full")
    load0, t0 = os.getloadavg(), time.time()
    auc = np.zeros((len(VARIANTS), len(seqs), len(a.seeds)))
    fps = np.zeros_like(auc)
    size = np.zeros_like(auc)  # median estimate size / ground-truth size, sqrt(w h / (w_gt h_gt))
    for i, (label, cfg_over, prm_over) in enumerate(VARIANTS):
        cfg, p = base.replace(**cfg_over), prm._replace(**prm_over)
        for j, s in enumerate(seqs):
            gt = np.asarray(s.groundtruth, np.float64)
            ok = np.all(np.isfinite(gt), axis=1) & (gt[:, 2] > 0) & (gt[:, 3] > 0)
            for k, seed in enumerate(a.seeds):
                res = run_sequence(jax.random.key(seed), cfg, p, s, s.init_box)
                auc[i, j, k] = metrics.evaluate(res.boxes, s.groundtruth, res.frame_times)["auc"]
                fps[i, j, k] = res.fps
                b = np.asarray(res.boxes, np.float64)[ok]
                size[i, j, k] = np.median(np.sqrt(b[:, 2] * b[:, 3] / (gt[ok, 2] * gt[ok, 3])))
            print(f"{label:32s} {s.name:28s} AUC {auc[i, j].mean():.3f} {np.round(auc[i, j], 3)}  size "
                  f"{np.median(size[i, j]):.2f}  FPS {np.median(fps[i, j]):.0f}  load {os.getloadavg()[0]:.2f}", flush=True)
        print(f"{label}: mean AUC {auc[i].mean():.4f}", flush=True)
    cv = cross_validate(auc.mean(axis=2), names, k=5, seed=0)
    rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    dirty = bool(subprocess.run(["git", "status", "--porcelain", "src"], cwd=ROOT, capture_output=True, text=True).stdout.strip())
    cpu = _machine.cpu()
    res = dict(date=datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"), git=rev + ("+dirty" if dirty else ""),
               cpu=cpu, python=platform.python_version(), jax=jax.__version__, load_start=load0, load_end=os.getloadavg(),
               seconds=time.time() - t0, variants=[v[0] for v in VARIANTS], seeds=a.seeds, targets=names,
               auc=auc.tolist(), fps=fps.tolist(), size=size.tolist(), cv=cv.as_dict())
    a.out.with_suffix(".json").write_text(json.dumps(res, indent=1))
    text = render(res)
    print(text)
    md = a.out.with_suffix(".md")
    if md.exists() and "## Reading" in md.read_text():  # written by hand: kept
        text = text.rstrip() + "\n\n## Reading" + md.read_text().split("## Reading", 1)[1]
    md.write_text(text)


def render(res) -> str:
    auc, fps, size = np.asarray(res["auc"]), np.asarray(res["fps"]), np.asarray(res["size"])
    labels, cv = res["variants"], res["cv"]
    lines = [
        "# A discriminative scale filter (DSST) in the default tracker", "",
        "Reproduce: `/work/main/.venv/bin/python experiments/scale_filter.py`", "",
        f"{res['date']}, {res['cpu']}, 2 cores; source {res['git']}, Python {res['python']}, JAX {res['jax']}; load "
        f"{[round(v, 2) for v in res['load_start']]} -> {[round(v, 2) for v in res['load_end']]}; {res['seconds']:.0f} s.", "",
        f"Preset `full` (N = 256) at its parameters on all {len(res['targets'])} targets of `../shared/data/otb`, "
        "the scale filter off or on at DSST's published settings (33 scales of step 1.02, learning rate 0.025, label "
        "width 1.44 steps, regularisation 0.01; nothing tuned), tracker seeds "
        f"{res['seeds']}. AUC: mean over the seeds. *Size*: the median over frames of the estimate's size over the "
        "ground truth's, `sqrt(w h / (w_gt h_gt))`, median over seeds. *CV*: per fold (5 folds of sequences, fold "
        "seed 0, the folds of the preset's selection) the variant with the best mean AUC on the other folds, scored "
        "on the held-out fold.", "",
        "| variant | mean AUC | seed means (min-max) | targets better / worse than off (by > 0.01) | median FPS |",
        "|---|---|---|---|---|",
    ]
    for i, label in enumerate(labels):
        bw = "" if i == 0 else better_worse(auc[i], auc[0])
        lines.append(f"| {label} | {auc[i].mean():.4f} | {seed_span(auc[i])} | {bw} | "
                     f"{np.median(fps[i]):.0f} |")
    lines += ["", f"Cross-validated choice: held-out mean AUC **{cv['score']:.4f}**; chosen per fold: "
              f"{', '.join(labels[c] for c in cv['chosen'])}; on all data: {labels[cv['final']]} "
              f"({cv['final_score']:.4f}).", "",
              "| target | " + " | ".join(f"{label}: AUC (size)" for label in labels) + " |", "|---|" + "---|" * len(labels)]
    for j, name in enumerate(res["targets"]):
        lines.append(f"| {name} | " + " | ".join(f"{auc[i, j].mean():.3f} ({np.median(size[i, j]):.2f})"
                                                 for i in range(len(labels))) + " |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
