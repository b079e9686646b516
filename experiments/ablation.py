"""Ablation of the paper's Fig. 5 and beyond, beside OpenCV's trackers, on every real target.

Modes: (a) color, (b) saliency, (c) fused (eq. 10), (d) asvm (+ ASVM),
(e) full (+ saliency re-detection), all with the one default TrackerParams,
N = 256. Each target is tracked with jaxsal.runner.run_sequence (compile timed
apart, steady-state FPS), scored with jaxsal.metrics (OTB one-pass rules), and
written in the OTB results layout under experiments/results/ablation/. The
OpenCV peers come from experiments/results/peers.json (experiments/peers/).

    python experiments/ablation.py            # ~15 min on 2 cores

writes experiments/results/ablation.md, ablation.json and, with matplotlib,
OTB-style success / precision plots in experiments/results/plots/.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import time
from pathlib import Path

import jax
import numpy as np

from jaxsal import datasets, metrics
from jaxsal.config import TrackerParams, config_for
from jaxsal.plots import PlotUnavailable, otb_plots
from jaxsal.runner import run_sequence

HERE = Path(__file__).resolve().parent
DATA = HERE.parent.parent / "shared" / "data" / "otb"
OUT = HERE / "results"
MODES = ("color", "saliency", "fused", "asvm", "full")
DEV = ("Couple", "Crossing", "Girl", "Jogging-1", "MotorRolling", "vot2015_bag")  # = tune.py's


def confidence_vs_iou(conf: np.ndarray, iou: np.ndarray, lost: np.ndarray) -> dict:
    """How the per-frame confidence relates to the IoU with the ground truth."""
    ok = np.isfinite(iou) & (iou >= 0) & np.isfinite(conf)
    conf, iou, lost = conf[ok], iou[ok], lost[ok]
    edges = np.quantile(conf, np.linspace(0, 1, 11))
    bins = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = (conf >= lo) & (conf <= hi)
        if m.any():
            bins.append({"conf_lo": float(lo), "conf_hi": float(hi), "n": int(m.sum()), "mean_iou": float(iou[m].mean()),
                         "fail_rate": float((iou[m] < 0.1).mean())})
    rank = lambda a: np.argsort(np.argsort(a)).astype(np.float64)  # noqa: E731
    spearman = float(np.corrcoef(rank(conf), rank(iou))[0, 1]) if len(conf) > 2 else float("nan")
    failed = iou < 0.1
    return {
        "frames": int(len(conf)), "spearman": spearman, "pearson": float(np.corrcoef(conf, iou)[0, 1]),
        "deciles": bins,
        "lost_frames": int(lost.sum()),
        "lost_precision": float(failed[lost].mean()) if lost.any() else float("nan"),  # P(IoU < 0.1 | lost)
        "lost_recall": float(lost[failed].mean()) if failed.any() else float("nan"),  # P(lost | IoU < 0.1)
        "iou_when_lost": float(iou[lost].mean()) if lost.any() else float("nan"),
        "iou_when_not_lost": float(iou[~lost].mean()) if (~lost).any() else float("nan"),
    }


def plots(curves: dict, out: Path) -> list[str]:
    try:
        return [str(p.relative_to(HERE.parent)) for p in otb_plots(curves, out)]
    except PlotUnavailable as exc:
        print(exc)
        return []


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DATA))
    ap.add_argument("--modes", nargs="+", default=list(MODES))
    ap.add_argument("--particles", type=int, default=256)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sequences", nargs="+")
    args = ap.parse_args(argv)

    seqs = datasets.list_sequences(args.data)
    if args.sequences:
        seqs = [s for s in seqs if s.name in args.sequences]
    attrs = {s.name: list(s.attributes) for s in seqs}
    params = TrackerParams()
    results_dir = OUT / "ablation"
    per: dict[str, dict] = {}
    conf_iou = {}
    load0 = os.getloadavg()
    for mode in args.modes:
        name = f"jaxsal-{mode}"
        per[name] = {}
        cfg = config_for(mode, n_particles=args.particles)
        all_conf, all_iou, all_lost = [], [], []
        for seq in seqs:
            frames = datasets.load_frames(seq)
            res = run_sequence(jax.random.key(args.seed), cfg, params, frames, seq.init_box)
            metrics.write_results(results_dir, name, seq.name, res.boxes, res.frame_times)
            ev = metrics.evaluate(res.boxes, seq.groundtruth, res.frame_times)
            ev.update(fps=res.fps, compile_seconds=res.compile_seconds, lost_frames=int(res.info.lost.sum()),
                      redetected_frames=int(res.info.redetected.sum()))
            per[name][seq.name] = ev
            err = metrics.toolkit_frame_errors(res.boxes, seq.groundtruth)
            iou = np.where(err["valid"], err["overlap"], np.nan)
            all_conf.append(res.info.confidence[1:]); all_iou.append(iou[1:]); all_lost.append(res.info.lost[1:])
            print(f"{name:>16} {seq.name:>26}: AUC {ev['auc']:.3f} P@20 {ev['precision_20']:.3f} "
                  f"FPS {res.fps:6.1f} compile {res.compile_seconds:5.1f}s lost {ev['lost_frames']}", flush=True)
        conf_iou[name] = confidence_vs_iou(np.concatenate(all_conf), np.concatenate(all_iou), np.concatenate(all_lost))

    # OpenCV peers: their result files (experiments/peers/run_peers.py) scored here with the
    # same metrics; FPS from peers.json (update() time, measured the same way).
    peers = {}
    peers_json = json.loads((OUT / "peers.json").read_text()) if (OUT / "peers.json").is_file() else {"trackers": {}}
    for tname in ("KCF", "CSRT", "MIL", "MedianFlow"):
        ps = {}
        for seq in seqs:
            f = OUT / "peers" / tname / f"{seq.name}.txt"
            if f.is_file():
                boxes, times = metrics.read_results(OUT / "peers", tname, seq.name)
                ev = metrics.evaluate(boxes, seq.groundtruth)
                ev["fps"] = peers_json["trackers"].get(tname, {}).get("per_sequence", {}).get(seq.name, {}).get("fps_total", float("nan"))
                ps[seq.name] = ev
        if ps:
            peers[f"opencv-{tname}"] = ps
    everything = {**per, **peers}
    summary = {n: metrics.summarize(ps, attrs) for n, ps in everything.items()}
    split = {}
    for n, ps in everything.items():
        for part, names in (("dev", [s for s in ps if s in DEV]), ("test", [s for s in ps if s not in DEV])):
            if names:
                split.setdefault(n, {})[part] = {"auc": float(np.mean([ps[s]["auc"] for s in names])),
                                                  "precision_20": float(np.mean([ps[s]["precision_20"] for s in names]))}
    curves = {n: summary[n]["mean"] for n in everything}
    plot_files = plots(curves, OUT / "plots")

    def fps_of(ev):
        return ev.get("fps", ev.get("fps_total", float("nan")))

    report = {
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "machine": platform.machine(),
        "cpus": os.cpu_count(), "jax": jax.__version__, "python": platform.python_version(),
        "load_avg_start": load0, "load_avg_end": os.getloadavg(),
        "git": subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=HERE).stdout.strip(),
        "particles": args.particles, "seed": args.seed, "params": {k: float(v) for k, v in params._asdict().items()},
        "per_sequence": everything, "summary": summary, "dev_test": split, "confidence_vs_iou": conf_iou, "plots": plot_files,
    }
    (OUT / "ablation.json").write_text(json.dumps(report, indent=1, default=float))

    names = list(everything)
    lines = [
        "# Ablation (paper Fig. 5) and OpenCV peers on the real targets",
        "",
        f"`python experiments/ablation.py` on {report['date']}, {report['machine']} x{report['cpus']}, JAX {report['jax']}, "
        f"git {report['git']}, N = {args.particles}, seed {args.seed}, one default `TrackerParams` for every target "
        f"(tuned on the dev targets {', '.join(DEV)} by experiments/tune.py; the re-detection gate by the dev sweeps in experiments/sweeps/ and experiments/select_defaults.py). Load average {load0[0]:.1f} at the start and "
        f"{report['load_avg_end'][0]:.1f} at the end (shared machine: FPS are indicative). OpenCV rows: "
        "experiments/results/peers.md (same metrics, ok == False frames keep OpenCV's last box).",
        "",
        "## Mean over targets",
        "",
        "| tracker | AUC | P@20 | dev AUC | test AUC | FPS (mean of per-target steady FPS) |",
        "|---|---|---|---|---|---|",
    ]
    for n in sorted(names, key=lambda n: -summary[n]["mean"]["auc"]):
        m = summary[n]["mean"]
        fps = np.mean([fps_of(ev) for ev in everything[n].values()])
        lines.append(f"| {n} | {m['auc']:.3f} | {m['precision_20']:.3f} | {split[n].get('dev', {}).get('auc', float('nan')):.3f} | "
                     f"{split[n].get('test', {}).get('auc', float('nan')):.3f} | {fps:.1f} |")
    lines += ["", "## AUC / P@20 per target", "", "| target | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for s in attrs:
        row = [f"{everything[n][s]['auc']:.3f} / {everything[n][s]['precision_20']:.2f}" if s in everything[n] else "-" for n in names]
        lines.append(f"| {s}{' (dev)' if s in DEV else ''} | " + " | ".join(row) + " |")
    all_attrs = sorted({a for v in attrs.values() for a in v})
    if all_attrs:
        lines += ["", "## Mean AUC per OTB attribute (targets with the attribute)", "", "| attribute | " + " | ".join(names) + " |",
                  "|---|" + "---|" * len(names)]
        for a in all_attrs:
            row = []
            for n in names:
                pa = summary[n].get("per_attribute", {}).get(a)
                row.append(f"{pa['auc']:.3f} ({pa['n']})" if pa else "-")
            lines.append(f"| {a} | " + " | ".join(row) + " |")
    lines += ["", "## Confidence against IoU (all frames after the first)", ""]
    for n, c in conf_iou.items():
        lines.append(f"- **{n}**: Spearman {c['spearman']:.2f}, Pearson {c['pearson']:.2f} over {c['frames']} frames; "
                     f"`lost` on {c['lost_frames']} frames, of which {100 * c['lost_precision']:.0f} % have IoU < 0.1; "
                     f"{100 * c['lost_recall']:.0f} % of IoU < 0.1 frames are flagged; mean IoU {c['iou_when_lost']:.2f} when lost, "
                     f"{c['iou_when_not_lost']:.2f} otherwise.")
    if "jaxsal-full" in conf_iou:
        lines += ["", "Mean IoU by confidence decile (jaxsal-full):", "", "| confidence | frames | mean IoU | IoU < 0.1 |", "|---|---|---|---|"]
        for b in conf_iou["jaxsal-full"]["deciles"]:
            lines.append(f"| {b['conf_lo']:.2f}-{b['conf_hi']:.2f} | {b['n']} | {b['mean_iou']:.3f} | {100 * b['fail_rate']:.0f} % |")
    if plot_files:
        lines += ["", "Plots: " + ", ".join(f"`{p}`" for p in plot_files)]
    (OUT / "ablation.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines[:20]))


if __name__ == "__main__":
    main()
