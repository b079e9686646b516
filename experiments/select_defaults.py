"""Choose the tracker defaults from a dev sweep, checked on more seeds (issue 5 "Tuning").

A single-seed random search overfits its winners (seed variance is about
+-0.03 AUC). So the top ``--top`` configurations of a ``jaxsal sweep`` on the
dev targets, and the current defaults, are re-scored on the same dev targets
with ``--seeds`` tracker seeds through :func:`jaxsal.sweep.evaluate_params`;
the one with the best mean AUC over all seeds is the choice. Only dev targets
are used: the test split is never looked at here.

    python experiments/select_defaults.py /work/sweeps/full_dev/results.json --top 6 --seeds 0 1 2

Writes experiments/results/select_defaults.{md,json}.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import numpy as np

from jaxsal import datasets, sweep
from jaxsal.config import TrackerParams, config_for

HERE = Path(__file__).resolve().parent
DATA = HERE.parent.parent / "shared" / "data" / "otb"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("results", help="results.json of a jaxsal sweep on the dev targets")
    ap.add_argument("--top", type=int, default=6)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = ap.parse_args()
    doc = json.loads(Path(args.results).read_text())
    swept = doc["swept"]
    top = doc["configurations"][: args.top]
    rows = [{}] + [{k: r[k] for k in swept} for r in top]  # row 0: the current defaults
    labels = ["current defaults"] + [f"sweep rank {r['rank']} (config {r['config']})" for r in top]
    seqs = [s for s in datasets.list_sequences(DATA) if s.name in set(doc["sequences"])]
    config = config_for(doc["mode"], n_particles=doc["particles"])
    params = sweep.stack_params(rows)
    aucs, precs = [], []
    t0 = time.perf_counter()
    for seed in args.seeds:
        res = sweep.evaluate_params(jax.random.key(seed), config, params, seqs, batch=len(rows))
        aucs.append(res.mean("auc"))
        precs.append(res.mean("precision_20"))
        print(f"seed {seed}: " + " ".join(f"{a:.3f}" for a in aucs[-1]), flush=True)
    auc, prec = np.asarray(aucs), np.asarray(precs)
    mean = auc.mean(axis=0)
    best = int(np.argmax(mean))
    out = {
        "sweep": str(args.results), "seeds": args.seeds, "sequences": [s.name for s in seqs], "mode": doc["mode"],
        "rows": [{"label": lab, "params": r, "auc_per_seed": auc[:, i].tolist(), "mean_auc": float(mean[i]),
                  "mean_precision_20": float(prec[:, i].mean())} for i, (lab, r) in enumerate(zip(labels, rows))],
        "best": best, "wall_s": time.perf_counter() - t0,
    }
    (HERE / "results" / "select_defaults.json").write_text(json.dumps(out, indent=1))
    lines = [
        "# Choosing the defaults (issue 5)",
        "",
        f"`python experiments/select_defaults.py {args.results} --top {args.top} --seeds {' '.join(map(str, args.seeds))}`: "
        f"the top {args.top} of the dev sweep and the current defaults, mode `{doc['mode']}`, N = {doc['particles']}, "
        f"re-scored on the {len(seqs)} dev targets with {len(args.seeds)} tracker seeds.",
        "",
        "| row | mean AUC | AUC per seed | mean P@20 | parameters |",
        "|---|---|---|---|---|",
    ]
    for i, r in enumerate(out["rows"]):
        mark = " **chosen**" if i == best else ""
        params_s = ", ".join(f"{k}={v:.4g}" for k, v in r["params"].items()) or "(TrackerParams())"
        lines.append(f"| {r['label']}{mark} | {r['mean_auc']:.3f} | {' / '.join(f'{a:.3f}' for a in r['auc_per_seed'])} | "
                     f"{r['mean_precision_20']:.3f} | {params_s} |")
    (HERE / "results" / "select_defaults.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    full = TrackerParams()._replace(**rows[best])
    print("\nchosen:", {k: round(float(v), 4) for k, v in full._asdict().items()})


if __name__ == "__main__":
    main()
