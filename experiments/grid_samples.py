"""How many histogram samples does the default tracker need? ``full`` at its parameters with coarser sampling grids.

A box's colour and ring histograms read a ``G x G`` grid of samples
(``TrackerConfig.grid``, 24 since the first feature kernels: 448 colour and
276 ring samples a box) and its saliency histogram a ``Gs x Gs`` one
(``saliency_grid``, 12: 112 samples). The step scores 264 boxes a frame, so
these ~232,000 samples are most of its work (README, the floor), and the
sweep's configuration-frame loses 0.61 of its 2.20 ms with ``G = 12``
(sweep_parts.md). Neither number was ever chosen on data. This runs ``full``
at its preset parameters (chosen at G = 24, Gs = 12; nothing re-tuned, so a
coarser grid is judged at parameters that were not chosen for it) on every
target of ``../shared/data/otb`` with each variant, 3 tracker seeds, and
reports per target and overall the mean AUC over seeds, the seed spread and
the cross-validated choice among the variants (the 5 folds of sequences of
the preset's selection, fold seed 0).

The rule, fixed before the first run: issue 15 accepts a change that the
cross-validated ablation shows not to lose accuracy, mean AUC within 0.005.
The default takes the cheapest variant (fewest samples a box) whose mean AUC
over the 19 targets and seeds 0, 1, 2 is at least the preset's minus 0.005
*and* which passes the same bar again on seeds 3, 4, 5 (``--seeds 3 4 5
--variants 0 K --name grid_samples_confirm``), where fresh seeds say whether
the first pass was luck (five variants tried against one bar would pass one
by chance now and then). If none passes both, the default stays.

    /work/main/.venv/bin/python experiments/grid_samples.py [--seeds 0 1 2] [--variants 0 1 2] [--name N]

Each variant runs in a process of its own (one process compiling every
variant's programs for every frame size ran out of the kernel's memory
mappings, ``vm.max_map_count``, in LLVM's JIT after ~3 variants) and leaves
its result in ``/tmp/<name>.<variant>.<seeds>.json``, so a rerun resumes.
Writes experiments/results/<name>.{md,json} (default grid_samples).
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

from jaxsal import datasets, histogram, metrics, presets
from jaxsal.runner import run_sequence
from jaxsal.sweep import cross_validate

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
OUT = HERE / "results"

# (label, TrackerConfig overrides); the first is the preset.
VARIANTS = [
    ("G 24, Gs 12 (the preset)", {}),
    ("G 20, Gs 12", {"grid": 20}),
    ("G 16, Gs 12", {"grid": 16}),
    ("G 12, Gs 12", {"grid": 12}),
    ("G 16, Gs 8", {"grid": 16, "saliency_grid": 8}),
]
BAR = 0.005


def samples(cfg) -> tuple[int, int, int]:
    """(colour, ring, saliency) samples a box at ``cfg``'s grids."""
    return (len(histogram.grid_samples(cfg.grid)[0]), len(histogram.ring_samples(cfg.grid, cfg.ring)[0]),
            len(histogram.grid_samples(cfg.saliency_grid)[0]))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "otb"))
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--variants", type=int, nargs="+", default=list(range(len(VARIANTS))),
                    help="indices into VARIANTS (0, the preset, first)")
    ap.add_argument("--name", default="grid_samples")
    ap.add_argument("--child", type=int, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    seqs = datasets.list_sequences(a.data)
    names = [s.name for s in seqs]
    base, prm = presets.preset("full")
    if a.child is not None:
        return child(a, base, prm, seqs)
    if a.variants[0] != 0:
        ap.error("--variants must start with 0 (the preset, the bar's reference)")
    variants = [VARIANTS[i] for i in a.variants]
    load0, t0 = os.getloadavg(), time.time()
    auc = np.zeros((len(variants), len(seqs), len(a.seeds)))
    fps = np.zeros_like(auc)
    for i, v in enumerate(a.variants):
        part = Path(f"/tmp/{a.name}.{v}.{'-'.join(map(str, a.seeds))}.json")
        if not part.exists():
            subprocess.run([sys.executable, __file__, "--child", str(v), "--seeds", *map(str, a.seeds), "--data", a.data,
                            "--name", a.name], check=True)
        r = json.loads(part.read_text())
        if r["targets"] != names:
            raise SystemExit(f"{part}: other targets than {a.data}'s; remove it")
        auc[i], fps[i] = r["auc"], r["fps"]
        print(f"{variants[i][0]}: mean AUC {auc[i].mean():.4f}", flush=True)
    cv = cross_validate(auc.mean(axis=2), names, k=5, seed=0)
    res = dict(date=datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"), git=_machine.source(),
               cpu=_machine.cpu(), python=platform.python_version(), jax=jax.__version__, load_start=load0,
               load_end=os.getloadavg(), seconds=time.time() - t0, variants=[v[0] for v in variants],
               overrides=[v[1] for v in variants], samples=[samples(base.replace(**v[1])) for v in variants],
               seeds=a.seeds, targets=names, auc=auc.tolist(), fps=fps.tolist(), cv=cv.as_dict(), bar=BAR)
    out = OUT / a.name
    out.with_suffix(".json").write_text(json.dumps(res, indent=1))
    text = render(res)
    print(text)
    md = out.with_suffix(".md")
    if md.exists() and "## Reading" in md.read_text():  # written by hand: kept
        text = text.rstrip() + "\n\n## Reading" + md.read_text().split("## Reading", 1)[1]
    md.write_text(text)


def child(a, base, prm, seqs) -> int:
    """One variant on every target and seed, in this process; writes its ``/tmp`` part file."""
    label, over = VARIANTS[a.child]
    cfg = base.replace(**over)
    auc = np.zeros((len(seqs), len(a.seeds)))
    fps = np.zeros_like(auc)
    for j, s in enumerate(seqs):
        for k, seed in enumerate(a.seeds):
            res = run_sequence(jax.random.key(seed), cfg, prm, s, s.init_box)
            auc[j, k] = metrics.evaluate(res.boxes, s.groundtruth, res.frame_times)["auc"]
            fps[j, k] = res.fps
        print(f"{label:26s} {s.name:28s} AUC {auc[j].mean():.3f} {np.round(auc[j], 3)}  "
              f"FPS {np.median(fps[j]):.0f}  load {os.getloadavg()[0]:.2f}", flush=True)
    part = Path(f"/tmp/{a.name}.{a.child}.{'-'.join(map(str, a.seeds))}.json")
    part.write_text(json.dumps(dict(targets=[s.name for s in seqs], auc=auc.tolist(), fps=fps.tolist())))
    return 0


def render(res) -> str:
    auc, fps = np.asarray(res["auc"]), np.asarray(res["fps"])
    labels, cv = res["variants"], res["cv"]
    lines = [
        "# Histogram samples of the default tracker: `full` with coarser sampling grids (issue 15)", "",
        "Reproduce: `/work/main/.venv/bin/python experiments/grid_samples.py "
        f"--seeds {' '.join(map(str, res['seeds']))}`" + ("" if len(labels) == len(VARIANTS) else
                                                          " --variants ..."), "",
        f"{res['date']}, {res['cpu']}, 2 cores; source {res['git']}, Python {res['python']}, JAX {res['jax']}; load "
        f"{[round(v, 2) for v in res['load_start']]} -> {[round(v, 2) for v in res['load_end']]}; {res['seconds']:.0f} s.", "",
        f"Preset `full` (N = 256) at its parameters on all {len(res['targets'])} targets of `../shared/data/otb`, "
        f"tracker seeds {res['seeds']}; G: samples per side of the colour and ring histograms' grid, Gs: of the "
        "saliency histogram's. AUC: mean over the seeds. *Bar*: the mean AUC at least the preset's minus "
        f"{res['bar']} (issue 15). *CV*: per fold (5 folds of sequences, fold seed 0, the folds of the preset's "
        "selection) the variant with the best mean AUC on the other folds, scored on the held-out fold. FPS: "
        "`run_sequence`'s steady state, one process, variants one after another (not a speed measurement: "
        "experiments/bench_tracker.py and bench_sweep.py are).", "",
        "| variant | samples a box (colour / ring / saliency) | mean AUC | - preset | seed means (min-max) | "
        "targets better / worse (by > 0.01) | bar | median FPS |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for i, label in enumerate(labels):
        bw = "" if i == 0 else better_worse(auc[i], auc[0])
        diff = auc[i].mean() - auc[0].mean()
        ok = "" if i == 0 else ("passes" if diff >= -res["bar"] else "fails")
        c, r, s = res["samples"][i]
        lines.append(f"| {label} | {c} / {r} / {s} | {auc[i].mean():.4f} | {diff:+.4f} | "
                     f"{seed_span(auc[i])} | {bw} | {ok} | {np.median(fps[i]):.0f} |")
    lines += ["", f"Cross-validated choice: held-out mean AUC **{cv['score']:.4f}**; chosen per fold: "
              f"{', '.join(labels[c] for c in cv['chosen'])}; on all data: {labels[cv['final']]} "
              f"({cv['final_score']:.4f}).", "",
              "| target | " + " | ".join(labels) + " |", "|---|" + "---|" * len(labels)]
    for j, name in enumerate(res["targets"]):
        lines.append(f"| {name} | " + " | ".join(f"{auc[i, j].mean():.3f}" for i in range(len(labels))) + " |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
