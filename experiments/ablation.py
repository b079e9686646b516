"""Ablation of the paper's Fig. 5 and beyond, beside OpenCV's trackers, on every real target, in one run.

Every mode is a preset of ``jaxsal.presets`` at **its own** parameters, chosen
by cross-validation over sequences (``experiments/cross_validate.py``, which runs
``jaxsal sweep --random K --folds 5`` per mode): (a) color, (b) saliency,
(c) fused (eq. 10), (d) asvm, (e) full (the default), and ``paper`` (the
paper as printed). Each target is tracked with jaxsal.runner.run_sequence
(frames streamed from their files, compile timed apart, steady-state FPS)
for three seeds, scored with jaxsal.metrics (OTB one-pass rules) and written
in the OTB results layout under experiments/results/ablation/. The OpenCV
peers (KCF, CSRT, MIL, MedianFlow) run first, in their own environment
(experiments/peers/README.md), on the same targets, and are scored here the
same way. Beside each mode's all-data score stands its cross-validated score
from the selection (each target scored by a setting chosen without it).

    python experiments/ablation.py            # ~40 min on 2 cores

Runs are stored per (mode, preset, seed, target) in experiments/results/ablation_runs/
(not committed), so an interrupted ablation resumes, and the tracking can be split
over processes first (``--only-run --modes color full`` in one, the other modes in
another), then one plain run writes the report from the stored runs.

writes experiments/results/ablation.md, ablation.json and OTB-style success /
precision plots in experiments/results/plots/.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace
from typing import NamedTuple

import jax
import numpy as np

import jaxsal
from jaxsal import datasets, metrics, presets
from jaxsal.cli.common import enable_compile_cache
from jaxsal.plots import PlotUnavailable, otb_plots
from jaxsal.runner import run_sequence

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
DATA = ROOT.parent / "shared" / "data" / "otb"
OUT = HERE / "results"
MODES = ("color", "saliency", "fused", "asvm", "full", "paper")
PEERS = ("KCF", "CSRT", "MIL", "MedianFlow")
PEER_PYTHON = HERE / "peers" / ".venv" / "bin" / "python"
RUNS = OUT / "ablation_runs"  # stored runs (not committed): resume, split over processes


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
    rank = lambda a: np.argsort(np.argsort(a)).astype(np.float64)
    spearman = float(np.corrcoef(rank(conf), rank(iou))[0, 1]) if len(conf) > 2 else float("nan")
    failed = iou < 0.1
    return {
        "frames": int(len(conf)), "spearman": spearman, "pearson": float(np.corrcoef(conf, iou)[0, 1]),
        "deciles": bins, "lost_frames": int(lost.sum()),
        "lost_precision": float(failed[lost].mean()) if lost.any() else float("nan"),
        "lost_recall": float(lost[failed].mean()) if failed.any() else float("nan"),
        "iou_when_lost": float(iou[lost].mean()) if lost.any() else float("nan"),
        "iou_when_not_lost": float(iou[~lost].mean()) if (~lost).any() else float("nan"),
    }


class Stored(NamedTuple):
    """What the report needs of a :class:`jaxsal.runner.RunResult`."""

    boxes: np.ndarray
    info: SimpleNamespace
    frame_times: np.ndarray
    compile_seconds: float
    fps: float


def run_tag(config, params) -> str:
    """A hash of the preset (config and parameters) and the versions: stored runs of another tracker are not reused."""
    text = repr((config, {k: float(v) for k, v in params._asdict().items()}, jax.__version__, jaxsal.__version__))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def stored_run(mode: str, tag: str, seed: int, seq, run) -> Stored:
    """``run()`` once per (mode, preset, seed, target): kept in RUNS so the ablation resumes and splits over processes."""
    path = RUNS / mode / f"{seq.name}-seed{seed}-{tag}.npz"
    if path.is_file():
        z = np.load(path)
        info = SimpleNamespace(confidence=z["confidence"], lost=z["lost"], redetected=z["redetected"])
        return Stored(z["boxes"], info, z["frame_times"], float(z["compile_seconds"]), float(z["fps"]))
    res = run()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.npz")
    np.savez(tmp, boxes=res.boxes, confidence=res.info.confidence, lost=res.info.lost, redetected=res.info.redetected,
             frame_times=res.frame_times, compile_seconds=res.compile_seconds, fps=res.fps)
    os.replace(tmp, path)
    return Stored(res.boxes, res.info, res.frame_times, res.compile_seconds, res.fps)


def run_peers(data: str, names: list[str]) -> dict:
    """OpenCV's trackers in their own venv, on the same targets, before jaxsal (one run)."""
    if not PEER_PYTHON.is_file():
        print(f"no peers environment ({PEER_PYTHON}); see experiments/peers/README.md. Using committed peer results.")
        return {"ran": False}
    t0 = time.time()
    cmd = [str(PEER_PYTHON), str(HERE / "peers" / "run_peers.py"), "--data", data, "--sequences", ",".join(names)]
    print("running OpenCV peers:", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, cwd=ROOT)
    return {"ran": True, "seconds": time.time() - t0}


def cv_scores(mode: str) -> dict | None:
    """The cross-validated result of the mode's parameter selection, if it has been run."""
    path = OUT / "select" / mode / "results.json"
    if not path.is_file():
        return None
    cv = json.loads(path.read_text()).get("cross_validation")
    return None if cv is None else {"score": cv["score"], "per_sequence": cv["per_sequence"], "folds": cv["folds"],
                                    "final_score": cv["final_score"], "source": str(path.relative_to(ROOT))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DATA))
    ap.add_argument("--modes", nargs="+", default=list(MODES))
    ap.add_argument("--particles", type=int, default=256)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--sequences", nargs="+")
    ap.add_argument("--no-peers", action="store_true", help="score the committed peer results instead of running them")
    ap.add_argument("--one-seed", nargs="*", default=[], metavar="MODE", help="modes run with the first seed only (to save time)")
    ap.add_argument("--only-run", action="store_true",
                    help="track and store the runs of --modes / --seeds, write no report (to split the work over processes)")
    args = ap.parse_args(argv)
    enable_compile_cache()  # JAX's persistent cache: a resumed or split ablation compiles each program once

    seqs = datasets.list_sequences(args.data)
    if args.sequences:
        seqs = [s for s in seqs if s.name in args.sequences]
    names = [s.name for s in seqs]
    attrs = {s.name: list(s.attributes) for s in seqs}
    load0 = os.getloadavg()
    peer_run = {"ran": False} if args.no_peers or args.only_run else run_peers(args.data, names)
    results_dir = OUT / "ablation"
    per: dict[str, dict] = {}       # tracker -> seq -> eval (seed 0, written as results files)
    seed_auc: dict[str, dict] = {}  # tracker -> seq -> [auc per seed]
    conf_iou, fps_total, params_used = {}, {}, {}
    for mode in args.modes:
        name = f"jaxsal-{mode}"
        config, params = presets.preset(mode, n_particles=args.particles)
        params_used[name] = {k: float(v) for k, v in params._asdict().items()}
        per[name], seed_auc[name] = {}, {s: [] for s in names}
        all_conf, all_iou, all_lost = [], [], []
        frames_n, secs = 0, 0.0
        tag = run_tag(config, params)
        seeds = args.seeds[:1] if mode in args.one_seed else args.seeds
        for seed in seeds:
            for seq in seqs:
                res = stored_run(mode, tag, seed, seq, functools.partial(run_sequence, jax.random.key(seed), config, params, seq, seq.init_box))
                if args.only_run:
                    print(f"{name:>16} seed {seed} {seq.name:>26}: done", flush=True)
                    continue
                ev = metrics.evaluate(res.boxes, seq.groundtruth, res.frame_times)
                seed_auc[name][seq.name].append(ev["auc"])
                frames_n += len(res.frame_times) - 1
                secs += float(np.sum(res.frame_times[1:]))
                if seed == seeds[0]:
                    metrics.write_results(results_dir, name, seq.name, res.boxes, res.frame_times)
                    ev.update(fps=res.fps, compile_seconds=res.compile_seconds, lost_frames=int(res.info.lost.sum()),
                              redetected_frames=int(res.info.redetected.sum()))
                    per[name][seq.name] = ev
                    err = metrics.toolkit_frame_errors(res.boxes, seq.groundtruth)
                    iou = np.where(err["valid"], err["overlap"], np.nan)
                    all_conf.append(res.info.confidence[1:])
                    all_iou.append(iou[1:])
                    all_lost.append(res.info.lost[1:])
                print(f"{name:>16} seed {seed} {seq.name:>26}: AUC {ev['auc']:.3f} P@20 {ev['precision_20']:.3f} "
                      f"FPS {res.fps:6.1f}", flush=True)
        if args.only_run:
            continue
        conf_iou[name] = confidence_vs_iou(np.concatenate(all_conf), np.concatenate(all_iou), np.concatenate(all_lost))
        fps_total[name] = frames_n / secs if secs > 0 else float("nan")

    if args.only_run:
        return
    peers_json = json.loads((OUT / "peers.json").read_text()) if (OUT / "peers.json").is_file() else {"trackers": {}}
    peers = {}
    for tname in PEERS:
        ps = {}
        for seq in seqs:
            if (OUT / "peers" / tname / f"{seq.name}.txt").is_file():
                boxes, _ = metrics.read_results(OUT / "peers", tname, seq.name)
                ev = metrics.evaluate(boxes, seq.groundtruth)
                stats = peers_json["trackers"].get(tname, {}).get("per_sequence", {}).get(seq.name, {})
                ev["fps"] = stats.get("fps_total", float("nan"))
                ev["frames"], ev["update_seconds"] = stats.get("frames"), stats.get("update_seconds")
                ps[seq.name] = ev
        if ps:
            peers[f"opencv-{tname}"] = ps
            fr = [e.get("frames") for e in ps.values()]
            us = [e.get("update_seconds") for e in ps.values()]
            fps_total[f"opencv-{tname}"] = (sum(fr) / sum(us)) if all(v is not None for v in fr + us) and sum(us) > 0 else \
                float(np.mean([e["fps"] for e in ps.values()]))
    everything = {**per, **peers}
    summary = {n: metrics.summarize(ps, attrs) for n, ps in everything.items()}
    cvs = {f"jaxsal-{m}": cv_scores(m) for m in args.modes}
    spread = {}
    for n, by_seq in seed_auc.items():
        means = np.mean(np.asarray([by_seq[s] for s in names]), axis=0)  # mean AUC per seed
        spread[n] = {"per_seed": means.tolist(), "mean": float(means.mean()), "min": float(means.min()), "max": float(means.max())}
    curves = {n: summary[n]["mean"] for n in everything}
    try:
        plot_files = [str(p.relative_to(ROOT)) for p in otb_plots(curves, OUT / "plots")]
    except PlotUnavailable as exc:
        print(exc)
        plot_files = []

    report = {
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "machine": platform.machine(),
        "cpus": os.cpu_count(), "jax": jax.__version__, "python": platform.python_version(),
        "load_avg_start": load0, "load_avg_end": os.getloadavg(), "peers_run": peer_run,
        "git": subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=HERE).stdout.strip(),
        "particles": args.particles, "seeds": args.seeds, "one_seed": args.one_seed, "params": params_used,
        "per_sequence": everything, "summary": summary, "seed_spread": spread, "cross_validated": cvs,
        "fps_total": fps_total, "confidence_vs_iou": conf_iou, "plots": plot_files,
    }
    (OUT / "ablation.json").write_text(json.dumps(report, indent=1, default=float))
    (OUT / "ablation.md").write_text(render(report, names, attrs) + "\n")
    print(render(report, names, attrs).split("## AUC per target")[0])


def render(report: dict, names: list[str], attrs: dict) -> str:
    everything, summary = report["per_sequence"], report["summary"]
    cvs, spread, fps = report["cross_validated"], report["seed_spread"], report["fps_total"]
    order = sorted(everything, key=lambda n: -summary[n]["mean"]["auc"])
    lines = [
        "# Ablation (paper Fig. 5) and OpenCV peers on every real target, in one run",
        "",
        f"`python experiments/ablation.py` on {report['date']}, {report['machine']} x{report['cpus']}, JAX {report['jax']}, "
        f"git {report['git']}, N = {report['particles']}, seeds {', '.join(map(str, report['seeds']))}"
        f"{' (' + ', '.join(report.get('one_seed') or []) + ': the first only)' if report.get('one_seed') else ''}; "
        f"{len(names)} targets. Every jaxsal mode runs at its own parameters (`jaxsal.presets`, chosen by "
        "`experiments/cross_validate.py`: 5-fold cross-validation over sequences). OpenCV peers "
        f"{'ran in this run' if report['peers_run'].get('ran') else 'are the committed results'} "
        "(experiments/peers/, default parameters; `ok == False` frames keep the last box). "
        f"Load average {report['load_avg_start'][0]:.1f} at the start, {report['load_avg_end'][0]:.1f} at the end.",
        "",
        "## Mean over targets",
        "",
        "AUC and P@20: seed 0 on every target (the OTB table); *CV AUC*: the cross-validated AUC of the mode's "
        "selection (each target scored by the setting chosen on the other folds), the estimate of what the mode "
        "gives on new footage; *seeds*: mean AUC of each seed; FPS: all frames / all tracking time (steady state).",
        "",
        "| tracker | AUC | P@20 | CV AUC | seeds (mean, min-max) | FPS |",
        "|---|---|---|---|---|---|",
    ]
    for n in order:
        m = summary[n]["mean"]
        cv = cvs.get(n)
        sp = spread.get(n)
        lines.append(f"| {n} | {m['auc']:.3f} | {m['precision_20']:.3f} | {cv['score']:.3f} |" if cv else
                     f"| {n} | {m['auc']:.3f} | {m['precision_20']:.3f} | - |")
        lines[-1] += (f" {sp['mean']:.3f} ({sp['min']:.3f}-{sp['max']:.3f}) |" if sp else " - |") + f" {fps.get(n, float('nan')):.0f} |"
    lines += ["", "## AUC per target (seed 0; CV: the cross-validated AUC of the mode's selection)", "",
              "| target | " + " | ".join(order) + " |", "|---|" + "---|" * len(order)]
    for s in names:
        row = []
        for n in order:
            if s not in everything[n]:
                row.append("-")
                continue
            cell = f"{everything[n][s]['auc']:.3f}"
            cv = cvs.get(n)
            if cv and s in cv["per_sequence"]:
                cell += f" (CV {cv['per_sequence'][s]:.3f})"
            row.append(cell)
        lines.append(f"| {s} | " + " | ".join(row) + " |")
    all_attrs = sorted({a for v in attrs.values() for a in v})
    if all_attrs:
        lines += ["", "## Mean AUC per OTB attribute (targets with the attribute)", "",
                  "| attribute | " + " | ".join(order) + " |", "|---|" + "---|" * len(order)]
        for a in all_attrs:
            row = []
            for n in order:
                pa = summary[n].get("per_attribute", {}).get(a)
                row.append(f"{pa['auc']:.3f} ({pa['n']})" if pa else "-")
            lines.append(f"| {a} | " + " | ".join(row) + " |")
    lines += ["", "## Confidence against IoU (seed 0, all frames after the first)", ""]
    for n, c in report["confidence_vs_iou"].items():
        lines.append(f"- **{n}**: Spearman {c['spearman']:.2f}, Pearson {c['pearson']:.2f} over {c['frames']} frames; "
                     f"`lost` on {c['lost_frames']} frames, of which {100 * c['lost_precision']:.0f} % have IoU < 0.1; "
                     f"{100 * c['lost_recall']:.0f} % of IoU < 0.1 frames are flagged; mean IoU {c['iou_when_lost']:.2f} "
                     f"when lost, {c['iou_when_not_lost']:.2f} otherwise.")
    if "jaxsal-full" in report["confidence_vs_iou"]:
        lines += ["", "Mean IoU by confidence decile (jaxsal-full):", "", "| confidence | frames | mean IoU | IoU < 0.1 |",
                  "|---|---|---|---|"]
        for b in report["confidence_vs_iou"]["jaxsal-full"]["deciles"]:
            lines.append(f"| {b['conf_lo']:.2f}-{b['conf_hi']:.2f} | {b['n']} | {b['mean_iou']:.3f} | {100 * b['fail_rate']:.0f} % |")
    lines += ["", "## Parameters of each mode", ""]
    for n, p in report["params"].items():
        lines.append(f"- **{n}**: " + ", ".join(f"{k}={v:.4g}" for k, v in p.items()))
    if report["plots"]:
        lines += ["", "Plots: " + ", ".join(f"`{p}`" for p in report["plots"])]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
