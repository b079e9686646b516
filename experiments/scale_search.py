"""Does the explicit scale search help the default tracker? ``full`` with ``scale_steps`` 0 / 3 / 5 (issue 12).

Issue 12 lists weak scale adaptation among the reasons a colour particle
filter drifts (a colour histogram prefers boxes inside the target) and an
explicit scale search among what the strongest classical trackers do. jaxsal
has one (:func:`jaxsal.appearance.scale_search`, ``TrackerConfig.scale_steps``:
after the estimate, the estimate's box at ``scale_step^k`` is scored by every
cue, the correlation template at each scale's own window, and the estimate
and the particles move towards the best scale by ``scale_rate``), but the
default ``full`` preset was selected with it off (it is a static config field,
which a sweep does not vary), so it was never measured.

This runs ``full`` at its preset parameters on every target of
``../shared/data/otb`` with ``scale_steps`` in {0 (the preset), 3, 5}
(``scale_step`` 1.04 and ``scale_rate`` 0.5, the library defaults: nothing is
tuned here), 3 tracker seeds each, and reports per target and overall the
mean AUC over seeds, the seed spread, FPS, and the cross-validated choice
among the three (the same 5 folds of sequences, fold seed 0, as the preset's
selection in experiments/results/select.md: per fold the variant with the best
mean AUC on the other folds is scored on the held-out fold).

    /work/main/.venv/bin/python experiments/scale_search.py [--steps 0 3 5] [--seeds 0 1 2]
    /work/main/.venv/bin/python experiments/scale_search.py --diagnose Bird2 Football1 uav123_10fps_wakeboard3

Writes experiments/results/scale_search.{md,json}; ``--diagnose`` instead tracks the named
targets (seed 1, off and 3 scales) and writes the estimate's size against the ground truth's
(``sqrt(w h / (w_gt h_gt))``) as the md's "Diagnosis" section. Each mode keeps the other's
sections of the md (and the hand-written "Reading").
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


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "otb"))
    ap.add_argument("--steps", type=int, nargs="+", default=[0, 3, 5])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--out", type=Path, default=OUT / "scale_search")
    ap.add_argument("--diagnose", nargs="+", metavar="TARGET", help="only the size diagnosis of these targets")
    a = ap.parse_args(argv)
    if a.diagnose:
        return diagnose(a)
    seqs = datasets.list_sequences(a.data)
    names = [s.name for s in seqs]
    base, prm = presets.preset("full")
    load0, t0 = os.getloadavg(), time.time()
    auc = np.zeros((len(a.steps), len(seqs), len(a.seeds)))
    fps = np.zeros_like(auc)
    for i, steps in enumerate(a.steps):
        cfg = base.replace(scale_steps=steps)
        for j, s in enumerate(seqs):
            for k, seed in enumerate(a.seeds):
                res = run_sequence(jax.random.key(seed), cfg, prm, s, s.init_box)
                auc[i, j, k] = metrics.evaluate(res.boxes, s.groundtruth, res.frame_times)["auc"]
                fps[i, j, k] = res.fps
            print(f"scale_steps={steps} {s.name:28s} AUC {auc[i, j].mean():.3f} {np.round(auc[i, j], 3)}  "
                  f"FPS {np.median(fps[i, j]):.0f}  load {os.getloadavg()[0]:.2f}", flush=True)
        print(f"scale_steps={steps}: mean AUC {auc[i].mean():.4f}", flush=True)
    per_target = auc.mean(axis=2)  # (variants, targets)
    cv = cross_validate(per_target, names, k=5, seed=0)
    rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    dirty = bool(subprocess.run(["git", "status", "--porcelain", "src"], cwd=ROOT, capture_output=True, text=True).stdout.strip())
    cpu = _machine.cpu()
    res = dict(date=datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"), git=rev + ("+dirty" if dirty else ""),
               cpu=cpu, python=platform.python_version(), jax=jax.__version__, load_start=load0, load_end=os.getloadavg(),
               seconds=time.time() - t0, steps=a.steps, seeds=a.seeds, targets=names, auc=auc.tolist(), fps=fps.tolist(),
               scale_step=base.scale_step, scale_rate=float(prm.scale_rate), cv=cv.as_dict())
    a.out.with_suffix(".json").write_text(json.dumps(res, indent=1))
    text = render(res)
    print(text)
    md = a.out.with_suffix(".md")
    if md.exists() and "## Diagnosis" in md.read_text():  # its own command (--diagnose) and the reading: kept
        text = text.rstrip() + "\n\n## Diagnosis" + md.read_text().split("## Diagnosis", 1)[1]
    md.write_text(text)


def diagnose(a):
    """Where the scale search takes the box: the estimate's size over the ground truth's, per target."""
    seqs = {s.name: s for s in datasets.list_sequences(a.data)}
    base, prm = presets.preset("full")
    lines = ["## Diagnosis", "",
             "`python experiments/scale_search.py --diagnose " + " ".join(a.diagnose) + "` (seed 1): the estimate's size "
             "over the ground truth's, `sqrt(w h / (w_gt h_gt))`, over the frames (10th / 50th / 90th percentile) and "
             "its median over the last quarter of the frames.", "",
             "| target | scale search | AUC | size ratio p10 / p50 / p90 | last quarter |", "|---|---|---|---|---|"]
    for name in a.diagnose:
        s = seqs[name]
        gt = np.asarray(s.groundtruth, np.float64)
        ok = np.all(np.isfinite(gt), axis=1) & (gt[:, 2] > 0) & (gt[:, 3] > 0)
        for steps in (0, 3):
            r = run_sequence(jax.random.key(1), base.replace(scale_steps=steps), prm, s, s.init_box)
            b = np.asarray(r.boxes, np.float64)[ok]
            ratio = np.sqrt(b[:, 2] * b[:, 3] / (gt[ok, 2] * gt[ok, 3]))
            q = np.percentile(ratio, [10, 50, 90])
            auc = metrics.evaluate(r.boxes, s.groundtruth, r.frame_times)["auc"]
            lines.append(f"| {name} | {'off' if steps == 0 else f'{steps} scales'} | {auc:.3f} | "
                         f"{q[0]:.2f} / {q[1]:.2f} / {q[2]:.2f} | {np.median(ratio[-max(1, len(ratio) // 4):]):.2f} |")
            print(lines[-1], flush=True)
    md = a.out.with_suffix(".md")
    text = md.read_text() if md.exists() else ""
    reading = ("\n## Reading" + text.split("## Reading", 1)[1]) if "## Reading" in text else ""  # written by hand: kept
    text = text.split("## Diagnosis")[0].split("## Reading")[0].rstrip() + "\n\n" + "\n".join(lines) + "\n" + reading
    md.write_text(text)


def render(res) -> str:
    auc, fps = np.asarray(res["auc"]), np.asarray(res["fps"])
    steps, cv = res["steps"], res["cv"]
    label = lambda s: "off (the preset)" if s == 0 else f"{s} scales"
    lines = [
        "# The explicit scale search in the default tracker (issue 12)", "",
        "Reproduce: `/work/main/.venv/bin/python experiments/scale_search.py`", "",
        f"{res['date']}, {res['cpu']}, 2 cores; source {res['git']}, Python {res['python']}, JAX {res['jax']}; load "
        f"{[round(v, 2) for v in res['load_start']]} -> {[round(v, 2) for v in res['load_end']]}; {res['seconds']:.0f} s.", "",
        f"Preset `full` (N = 256) at its parameters on all {len(res['targets'])} targets of `../shared/data/otb`, "
        f"`scale_steps` varied (scale step {res['scale_step']}, `scale_rate` {res['scale_rate']}, the library defaults; "
        f"nothing tuned), tracker seeds {res['seeds']}. AUC: mean over the seeds. *CV*: per fold (5 folds of sequences, "
        "fold seed 0, the folds of the preset's selection) the variant with the best mean AUC on the other folds, "
        "scored on the held-out fold.", "",
        "| scale search | mean AUC | seed means (min-max) | targets better / worse than off (by > 0.01) | median FPS |",
        "|---|---|---|---|---|",
    ]
    off = auc[steps.index(0)] if 0 in steps else None
    for i, s in enumerate(steps):
        bw = better_worse(auc[i], off) if off is not None and s != 0 else ""
        lines.append(f"| {label(s)} | {auc[i].mean():.4f} | {seed_span(auc[i])} | {bw} | "
                     f"{np.median(fps[i]):.0f} |")
    lines += ["", f"Cross-validated choice: held-out mean AUC **{cv['score']:.4f}**; chosen per fold: "
              f"{', '.join(label(steps[c]) for c in cv['chosen'])}; on all data: {label(steps[cv['final']])} "
              f"({cv['final_score']:.4f}).", "",
              "| target | " + " | ".join(label(s) for s in steps) + " |", "|---|" + "---|" * len(steps)]
    for j, name in enumerate(res["targets"]):
        lines.append(f"| {name} | " + " | ".join(f"{auc[i, j].mean():.3f}" for i in range(len(steps))) + " |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
