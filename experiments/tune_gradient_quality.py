"""Does the tuning gradient point where the loss goes? Both histogram gradients against smoothed differences (issue 16).

At preset ``color``'s parameters (N = 64) on real targets, for each tracker key
``k`` of ``--keys``: the gradient of the tuning loss (``jaxsal.tune``, DIoU)
in the unconstrained coordinates of the seven names that
``experiments/tune_vs_random.py`` searches, with ``histogram_gradient`` =
``none`` and ``bilinear``, and the central differences of the same loss at
steps ``h`` of ``--steps`` in those coordinates (forward values of the same
compiled call: the differences are of the true tracker's loss, jumps
included). Averaged over the keys, the differences are those of the expected
loss, which is what a search over settings optimises; the question is which
gradient agrees with them: per parameter the sign, and over all seven the
cosine of the two vectors (the key-averaged gradient against the
key-averaged difference), per target.

    python experiments/tune_gradient_quality.py [--targets Couple Girl] [--frames 40] [--keys 8]

Writes experiments/results/tune_gradient_quality.{md,json}.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import time
from pathlib import Path

import _machine  # experiments/_machine.py
import numpy as np

from jaxsal.config import HISTOGRAM_GRADIENTS as MODES  # ("none", "bilinear"): compared by name below

HERE = Path(__file__).resolve().parent
DATA = HERE.parent.parent / "shared" / "data" / "otb"
NAMES = ("lam", "lam_ring", "sigma_pos", "sigma_scale", "sigma_aspect", "velocity", "update_rate")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--targets", nargs="+", default=["Couple", "Girl", "Crossing"])
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--keys", type=int, default=8)
    ap.add_argument("--steps", type=float, nargs="+", default=[0.05, 0.2])
    ap.add_argument("--particles", type=int, default=64)
    ap.add_argument("--out", default=str(HERE / "results"))
    args = ap.parse_args()

    import jax

    from jaxsal import datasets, presets, sweep, tune
    from jaxsal.tune import descent, transforms

    t_all, load0 = time.time(), os.getloadavg()[0]
    by_name = {s.name: s for s in datasets.list_sequences(DATA)}
    _, base = presets.preset("color", n_particles=args.particles)
    u0 = transforms.encode(NAMES, [[float(getattr(base, n)) for n in NAMES]])[0]
    rows = [u0]
    for h in args.steps:
        for i in range(len(NAMES)):
            e = np.zeros(len(NAMES), np.float32)
            e[i] = h
            rows += [u0 + e, u0 - e]
    u = np.stack(rows)
    programs = sweep.Programs()
    results = {}
    for name in args.targets:
        seq = tune.first_frames(by_name[name], args.frames)
        frames = np.asarray(datasets.load_frames(seq))
        per = {}
        for mode in MODES:
            cfg, _ = presets.preset("color", n_particles=args.particles, histogram_gradient=mode)
            grads, diffs, losses = [], [], []
            for k in range(args.keys):
                out = descent.value_and_grad(jax.random.key(k), cfg, base, NAMES, frames, seq.groundtruth, u,
                                             programs=programs)
                grads.append(out.grad[0])
                losses.append(float(out.loss[0]))
                d = []
                for j, h in enumerate(args.steps):
                    off = 1 + 2 * len(NAMES) * j
                    d.append([(out.loss[off + 2 * i] - out.loss[off + 2 * i + 1]) / (2 * h) for i in range(len(NAMES))])
                diffs.append(d)
            per[mode] = {"grad": np.asarray(grads).tolist(), "diff": np.asarray(diffs).tolist(), "loss": losses}
            print(name, mode, "mean grad", np.round(np.mean(grads, 0), 3), flush=True)
        # The forward values do not depend on the mode: the differences must agree to round-off.
        per["diff_mode_gap"] = float(np.abs(np.asarray(per["none"]["diff"]) - np.asarray(per["bilinear"]["diff"])).max())
        results[name] = per

    def cos(a, b):
        a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
        return float(a @ b / max(np.linalg.norm(a) * np.linalg.norm(b), 1e-30))

    summary = {}
    for name, per in results.items():
        d_mean = np.mean(per["none"]["diff"], axis=0)  # (steps, names): the expected loss's differences
        summary[name] = {}
        for mode in MODES:
            g = np.asarray(per[mode]["grad"])
            gm = g.mean(0)
            summary[name][mode] = {
                "cos_mean": [cos(gm, d_mean[j]) for j in range(len(args.steps))],
                "cos_per_key": [[cos(g[k], np.asarray(per[mode]["diff"])[k, j]) for k in range(args.keys)]
                                for j in range(len(args.steps))],
                "sign_agree": [[bool(np.sign(gm[i]) == np.sign(d_mean[j, i])) for i in range(len(NAMES))]
                               for j in range(len(args.steps))],
                "grad_mean": gm.tolist(), "grad_sd": g.std(0).tolist(),
            }
        summary[name]["diff_mean"] = d_mean.tolist()
        summary[name]["diff_sd"] = np.std(per["none"]["diff"], axis=0).tolist()

    rev = subprocess.run(["git", "-C", str(HERE), "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    doc = {"machine": _machine.cpu(), "python": platform.python_version(), "jax": jax.__version__, "source": rev,
           "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"), "load_start": load0,
           "load_end": os.getloadavg()[0], "wall_s": time.time() - t_all, "args": vars(args), "names": list(NAMES),
           "results": results, "summary": summary}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "tune_gradient_quality.json").write_text(json.dumps(doc, indent=1) + "\n")
    (out / "tune_gradient_quality.md").write_text(render(doc))
    print(f"wrote {out / 'tune_gradient_quality.md'} in {doc['wall_s']:.0f} s")


def render(doc: dict) -> str:
    a, names = doc["args"], doc["names"]
    lines = [
        "# Which way does the tuning gradient point? (issue 16)", "",
        f"    python experiments/tune_gradient_quality.py --targets {' '.join(a['targets'])} --frames {a['frames']} "
        f"--keys {a['keys']} --steps {' '.join(map(str, a['steps']))}", "",
        f"{doc['date']}, {doc['machine']}, Python {doc['python']}, JAX {doc['jax']}, source {doc['source']}; "
        f"{doc['wall_s'] / 60:.1f} min.", "",
        f"Preset `color` at N = {a['particles']}, its own parameters, the first {a['frames']} frames of each target; "
        f"gradients of the tuning loss (DIoU) in the unconstrained coordinates of {', '.join(names)}, and central "
        f"differences of the same loss at steps h = {', '.join(map(str, a['steps']))} in those coordinates, for "
        f"{a['keys']} tracker keys. *cos* = cosine between the key-averaged gradient and the key-averaged difference "
        "(the expected loss's slope); *per key*: the median over keys of the cosine of one key's gradient with the "
        "same key's difference; *signs*: parameters whose key-averaged gradient has the sign of the averaged "
        "difference, of 7.", "",
        "| target | histogram gradient | " + " | ".join(f"cos (h = {h})" for h in a["steps"]) + " | "
        + " | ".join(f"per key (h = {h})" for h in a["steps"]) + " | " + " | ".join(f"signs (h = {h})" for h in a["steps"]) + " |",
        "|---|---|" + "---|" * (3 * len(a["steps"])),
    ]
    for name, s in doc["summary"].items():
        for mode in MODES:
            m = s[mode]
            lines.append(f"| {name} | `{mode}` | " + " | ".join(f"{c:+.2f}" for c in m["cos_mean"]) + " | "
                         + " | ".join(f"{np.median(c):+.2f}" for c in m["cos_per_key"]) + " | "
                         + " | ".join(str(sum(x)) for x in m["sign_agree"]) + " |")
    lines += ["", "Per parameter (key-averaged; ± the standard deviation over keys):", "",
              "| target | | " + " | ".join(names) + " |", "|---|---|" + "---|" * len(names)]
    for name, s in doc["summary"].items():
        for j, h in enumerate(a["steps"]):
            lines.append(f"| {name} | difference, h = {h} | " + " | ".join(
                f"{v:+.3f} ± {sd:.3f}" for v, sd in zip(s["diff_mean"][j], s["diff_sd"][j])) + " |")
        for mode in MODES:
            lines.append(f"| {name} | gradient, `{mode}` | " + " | ".join(
                f"{v:+.3f} ± {sd:.3f}" for v, sd in zip(s[mode]["grad_mean"], s[mode]["grad_sd"])) + " |")
    gap = max(doc["results"][n]["diff_mode_gap"] for n in doc["results"])
    lines += ["", f"The two modes' differences (forward values) agree to {gap:.1e}: the modes differ in the derivative only.", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
