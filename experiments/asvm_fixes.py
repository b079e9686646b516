"""What issue 13's three ASVM fixes change in the tracker: ``full`` with the fixed solver vs the defects put back.

Issue 13 fixed three defects of the ASVM solver (``jaxsal.svm.core``) and
asked what the fixes change in the ablation. This tracks every target of
``../shared/data/otb`` with the default ``full`` preset at its preset
parameters, 3 tracker seeds, twice, each in its own process (the compiled
programs differ):

* ``fixed``: the library as it is;
* ``legacy``: the same with the three defects put back by patching the
  solver before anything is traced: (1) a frame that adds no sample still
  runs Step 3 (every non-SV's r counter rises, so non-SVs leave after l
  frames without learning; ``kernel._learn`` without its final "nothing
  learned: keep the buffer"); (2) the bias fallback when no SV is free takes
  libsvm's upper and lower sets the wrong way round (``core._rho`` with
  U = {a = 0, y = -1} u {a = C, y = +1}); (3) counting starts at the first
  round, even while the buffer holds one class or no SV (``core.prune``
  without ``started``).

Nothing is tuned: both run the preset's parameters, so the difference is the
solver's. Reports per target and overall the mean AUC over seeds and the
paired difference.

    /work/main/.venv/bin/python experiments/asvm_fixes.py [--seeds 0 1 2]

Writes experiments/results/asvm_fixes.{md,json}.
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

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
OUT = HERE / "results"


def _put_defects_back():
    """Patch jaxsal's solver to its pre-issue-13 behaviour (before any program is traced)."""
    import jax
    import jax.numpy as jnp

    from jaxsal import kernel, svm
    from jaxsal.svm import core

    def rho_legacy(state, C):
        big = jnp.finfo(state.alpha.dtype).max / 4
        yg = state.y * state.grad
        free = state.active & (state.alpha > 0) & (state.alpha < C)
        nfree = jnp.sum(free)
        mean_free = jnp.sum(jnp.where(free, yg, 0.0)) / jnp.maximum(nfree, 1)
        pos, neg = state.y > 0, state.y < 0
        at0, atC = state.alpha <= 0, state.alpha >= C
        upper = state.active & ((at0 & neg) | (atC & pos))  # defect 2: the sets swapped
        lower = state.active & ((at0 & pos) | (atC & neg))
        ub = jnp.min(jnp.where(upper, yg, big))
        lb = jnp.max(jnp.where(lower, yg, -big))
        has_ub, has_lb = jnp.any(upper), jnp.any(lower)
        mid = jnp.where(has_ub & has_lb, 0.5 * (ub + lb), jnp.where(has_ub, ub, jnp.where(has_lb, lb, 0.0)))
        return jnp.where(nfree > 0, mean_free, mid).astype(state.rho.dtype)

    def prune_legacy(state, params, *, added=True):
        dt = state.alpha.dtype
        sv = core.support_mask(state, params)
        nonsv = state.active & ~sv
        r = state.r + (nonsv & ~state.fresh).astype(jnp.int32)  # defect 3: counted from the first round
        drop = nonsv & (r.astype(dt) >= jnp.asarray(params.l, dt))
        active = state.active & ~drop
        return state._replace(r=jnp.where(drop, 0, r), active=active, fresh=jnp.zeros_like(state.fresh),
                              alpha=jnp.where(active, state.alpha, 0.0), grad=jnp.where(active, state.grad, 0.0),
                              started=jnp.ones_like(state.started))

    from jaxsal import appearance

    def learn_legacy(config, params, maps, svm_state, box, learn, n_iter, feats=None):
        sp = appearance.svm_params(params)
        boxes, labels = kernel._svm_boxes(box, params.neg_distance)
        if feats is None:
            feats = appearance.box_features(config, maps, boxes)
        mask = (jnp.sum(feats.color, axis=-1) > 0) & learn
        new = svm.add_samples(svm_state, appearance.svm_features(feats, params), labels, sp, kernel="rbf", mask=mask)
        new = svm.fit_steps(new, sp, kernel="rbf", n_iter=n_iter)
        return svm.prune(new, sp)  # defect 1: an empty frame is a round too

    core._rho = rho_legacy
    core.prune = svm.prune = prune_legacy
    kernel._learn = learn_legacy
    del jax


def child(variant, data, seeds, out):
    if variant == "legacy":
        _put_defects_back()
    import jax
    import numpy as np

    from jaxsal import datasets, metrics, presets
    from jaxsal.runner import run_sequence

    seqs = datasets.list_sequences(data)
    cfg, prm = presets.preset("full")
    auc = np.zeros((len(seqs), len(seeds)))
    for j, s in enumerate(seqs):
        for k, seed in enumerate(seeds):
            res = run_sequence(jax.random.key(seed), cfg, prm, s, s.init_box)
            auc[j, k] = metrics.evaluate(res.boxes, s.groundtruth, res.frame_times)["auc"]
        print(f"{variant} {s.name:28s} AUC {auc[j].mean():.3f} {np.round(auc[j], 3)}", flush=True)
    Path(out).write_text(json.dumps(dict(targets=[s.name for s in seqs], auc=auc.tolist())))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "otb"))
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--child", choices=("fixed", "legacy"), help=argparse.SUPPRESS)
    ap.add_argument("--child-out", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        return child(a.child, a.data, a.seeds, a.child_out)
    import jax
    import numpy as np

    load0, t0 = os.getloadavg(), time.time()
    runs = {}
    for variant in ("fixed", "legacy"):
        tmp = OUT / f".asvm_fixes_{variant}.json"
        subprocess.run([sys.executable, __file__, "--child", variant, "--child-out", str(tmp), "--data", a.data,
                        "--seeds", *map(str, a.seeds)], check=True)
        runs[variant] = json.loads(tmp.read_text())
        tmp.unlink()
    names = runs["fixed"]["targets"]
    auc = np.array([runs[v]["auc"] for v in ("fixed", "legacy")])  # (2, targets, seeds)
    rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    cpu = _machine.cpu()
    res = dict(date=datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"), git=rev, cpu=cpu,
               python=platform.python_version(), jax=jax.__version__, load_start=load0, load_end=os.getloadavg(),
               seconds=time.time() - t0, seeds=a.seeds, targets=names, variants=["fixed", "legacy"],
               auc=auc.tolist())
    (OUT / "asvm_fixes.json").write_text(json.dumps(res, indent=1))
    text = render(res)
    print(text)
    (OUT / "asvm_fixes.md").write_text(text)


def render(res) -> str:
    import numpy as np

    auc = np.array(res["auc"])
    d = auc[0] - auc[1]  # fixed - legacy, per target and seed
    L = ["# Issue 13's ASVM fixes in the tracker: `full`, fixed solver vs the defects put back\n",
         f"{res['date']}, git {res['git']}, {res['cpu']} (2 cores), Python {res['python']}, JAX {res['jax']}; "
         f"load {res['load_start'][0]:.2f} -> {res['load_end'][0]:.2f}; {res['seconds'] / 60:.1f} min. "
         f"`python experiments/asvm_fixes.py` (seeds {', '.join(map(str, res['seeds']))}; see its docstring for "
         "what `legacy` patches back). The `full` preset at its preset parameters; OTB AUC per target, mean over "
         "seeds.\n",
         "| target | fixed | legacy | fixed - legacy | seeds where fixed > / = / < legacy |", "|---|---|---|---|---|"]
    for j, name in enumerate(res["targets"]):
        gt, eq, lt = int(np.sum(d[j] > 1e-9)), int(np.sum(np.abs(d[j]) <= 1e-9)), int(np.sum(d[j] < -1e-9))
        L.append(f"| {name} | {auc[0, j].mean():.3f} | {auc[1, j].mean():.3f} | {d[j].mean():+.3f} | {gt} / {eq} / {lt} |")
    per_seed = auc.mean(axis=1)  # (2, seeds)
    L.append(f"| **mean** | **{auc[0].mean():.4f}** | **{auc[1].mean():.4f}** | **{d.mean():+.4f}** | "
             f"{int(np.sum(d > 1e-9))} / {int(np.sum(np.abs(d) <= 1e-9))} / {int(np.sum(d < -1e-9))} |")
    L.append("")
    L.append("Per seed (mean over targets): fixed " + ", ".join(f"{v:.4f}" for v in per_seed[0]) + "; legacy "
             + ", ".join(f"{v:.4f}" for v in per_seed[1]) + ". Paired difference over the "
             f"{d.size} (target, seed) runs: mean {d.mean():+.4f}, std {d.std():.4f}; over targets' means: "
             f"std {d.mean(axis=1).std():.4f}.")
    return "\n".join(L) + "\n"


if __name__ == "__main__":
    main()
