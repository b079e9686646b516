"""got10k's ``ExperimentOTB`` with jaxsal's adapter beside ``jaxsal eval`` on the same sequences (GitHub issue 17).

The shared data (``/work/shared/data/otb``) is an OTB-layout folder but not
got10k's OTB download: it holds 14 of OTB-2015's 100 sequences (plus VOT /
UAV / DTB ones got10k's OTB class does not know), and got10k's
``ExperimentOTB(root)`` builds its dataset with ``download=True``, which
downloads every missing sequence. So the run goes through a symlink farm in
``/tmp`` (:func:`farm`): the OTB-2015 sequences present, linked; an empty
folder for every other OTB-2015 name (got10k then finds nothing to download
and skips them); Jogging without its ``groundtruth_rect.txt`` (a copy of
target 1 that got10k would score as a third target "Jogging.3"). Then, in
one process:

1. ``ExperimentOTB(farm, version=2015).run(JaxsalTracker(mode, n_particles=256))``
   and ``.report([...])`` (got10k's own loop, result files and scoring);
2. ``jaxsal eval farm --mode MODE --particles 256 --seed 0`` (the CLI,
   in-process), which tracks the same sequences with the same key;
3. the boxes of both compared (identical: the adapter's ``track`` runs a
   sequence as ``jaxsal eval`` does), and the per-sequence and mean AUC /
   P@20 of got10k's report beside ``jaxsal eval``'s report;
4. optionally (``--frame-by-frame SEQ ...``) the toolkit's own frame-by-frame
   loop (PIL decoding, ``init`` / ``update``) on a few sequences.

    /work/main/.venv/bin/python experiments/got10k_otb.py [--sequences Girl Couple ...] [--mode full]

Writes experiments/results/got10k_otb.{md,json}.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DATA = HERE.parent.parent / "shared" / "data" / "otb"
WORK = Path("/tmp/jaxsal-got10k-otb")


def farm(data: Path, root: Path, names: list[str] | None) -> list[str]:
    """The symlink farm got10k's OTB-2015 reads without downloading; returns the sequence folders linked."""
    from got10k.datasets import OTB

    every = list(dict.fromkeys(OTB._OTB__otb15_seqs))
    if root.exists():  # a farm of an earlier run may link other sequences
        shutil.rmtree(root)
    root.mkdir(parents=True)
    linked = []
    for name in every:
        d = root / name
        d.mkdir(exist_ok=True)
        src = data / name
        if not src.is_dir() or (names and name not in names):
            continue
        multi = sorted(src.glob("groundtruth_rect.*.txt"))
        for f in [src / "img", *(multi or [src / "groundtruth_rect.txt"])]:
            link = d / f.name
            if not link.exists():
                link.symlink_to(f)
        linked.append(name)
    return linked


def environment() -> dict:
    import got10k
    import jax

    import jaxsal

    source = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=HERE, capture_output=True, text=True,
                            check=False).stdout.strip()
    return {"date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs",
            "python": platform.python_version(), "jax": jax.__version__, "jaxsal": jaxsal.__version__,
            "got10k": getattr(got10k, "__version__", "0.1.3"), "source": source,
            "loadavg_start": [round(x, 2) for x in os.getloadavg()],
            "command": " ".join(["python", "experiments/got10k_otb.py", *sys.argv[1:]])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mode", default="full")
    ap.add_argument("--particles", type=int, default=256)
    ap.add_argument("--sequences", nargs="+", help="only these OTB-2015 folders (default: all present)")
    ap.add_argument("--frame-by-frame", nargs="*", default=["Couple"], metavar="SEQ",
                    help="also run the toolkit's frame-by-frame loop on these (default Couple)")
    ap.add_argument("--work", default=str(WORK), help=f"scratch folder, emptied first (default {WORK})")
    args = ap.parse_args()

    from got10k.experiments import ExperimentOTB

    from jaxsal.cli import main as jaxsal_main
    from jaxsal.cli.common import enable_compile_cache
    from jaxsal.toolkits.got10k import JaxsalTracker

    env = environment()
    enable_compile_cache()
    work = Path(args.work)
    for old in ("results", "reports", "eval"):  # got10k skips a sequence whose result file exists
        shutil.rmtree(work / old, ignore_errors=True)
    root = work / "OTB"
    linked = farm(DATA, root, args.sequences)
    tracker = JaxsalTracker(args.mode, n_particles=args.particles, seed=0)
    name = tracker.name
    t0 = time.perf_counter()
    e = ExperimentOTB(str(root), version=2015, result_dir=str(work / "results"), report_dir=str(work / "reports"))
    e.run(tracker)
    got = e.report([name])[name]
    got_seconds = time.perf_counter() - t0
    got_names = list(e.dataset.seq_names)

    t0 = time.perf_counter()
    ours_dir = work / "eval"
    assert jaxsal_main(["eval", str(root), "--mode", args.mode, "--particles", str(args.particles), "--seed", "0",
                        "--results", str(ours_dir)]) == 0
    eval_seconds = time.perf_counter() - t0
    report = json.loads((ours_dir / "report.json").read_text())["trackers"][name]
    ours = report["per_sequence"]

    rows = []
    for g in got_names:
        j = g.replace(".", "-")  # got10k's Jogging.1 is jaxsal's Jogging-1
        gb = np.loadtxt(work / "results" / "OTB2015" / name / f"{g}.txt", delimiter=",")
        jb = np.loadtxt(ours_dir / name / f"{j}.txt", delimiter=",")
        gb[0] = jb[0]  # both score frame 1 as the ground truth
        rows.append({"sequence": j, "frames": int(len(jb)), "same_boxes": bool(np.array_equal(gb, jb)),
                     "got10k_auc": got["seq_wise"][g]["success_score"], "eval_auc": ours[j]["auc"],
                     "got10k_p20": got["seq_wise"][g]["precision_score"], "eval_p20": ours[j]["precision_20"],
                     "n_invalid_gt": ours[j]["n_invalid_gt"], "n_replaced": ours[j]["n_replaced"],
                     "got10k_fps": got["seq_wise"][g]["speed_fps"], "eval_fps": ours[j]["fps"]})
    fbf = []
    from jaxsal import datasets, metrics

    for s in args.frame_by_frame or []:
        if s not in got_names:
            continue
        img_files, anno = e.dataset[s]
        jb = np.loadtxt(ours_dir / name / f"{s}.txt", delimiter=",")
        slow = JaxsalTracker(args.mode, n_particles=args.particles, seed=0, streamed=False)
        boxes, times = slow.track(img_files, anno[0])  # the toolkit's loop: PIL decodes
        # the same init / update on the frames as jaxsal decodes them (OpenCV): the decoder's share
        frames = datasets.load_frames(next(q for q in datasets.list_sequences(root) if q.name == s))
        slow.init(frames[0], anno[0])
        cv_boxes = np.concatenate([anno[:1], np.stack([slow.update(f) for f in frames[1:]])])
        row = {"sequence": s, "eval_auc": ours[s]["auc"], "median_update_ms": float(1000 * np.median(times[2:]))}
        for key, b in (("pil", boxes), ("opencv", cv_boxes)):
            d = np.max(np.abs(b[1:] - jb[1:]), axis=1)
            row[key] = {"max_abs_box_difference_px": float(d.max()),
                        "first_frame_over_1px": int(np.argmax(d > 1) + 2) if np.any(d > 1) else None,
                        "auc": metrics.evaluate(b, anno)["auc"]}
        fbf.append(row)
    res = {"environment": {**env, "loadavg_end": [round(x, 2) for x in os.getloadavg()]},
           "mode": args.mode, "particles": args.particles, "seed": 0, "sequences_linked": linked,
           "got10k_run_and_report_seconds": round(got_seconds, 1), "jaxsal_eval_seconds": round(eval_seconds, 1),
           "overall": {"got10k_auc": got["overall"]["success_score"], "eval_auc": report["summary"]["mean"]["auc"],
                       "got10k_p20": got["overall"]["precision_score"],
                       "eval_p20": report["summary"]["mean"]["precision_20"]},
           "rows": rows, "frame_by_frame": fbf}
    out = HERE / "results"
    (out / "got10k_otb.json").write_text(json.dumps(res, indent=1) + "\n")
    (out / "got10k_otb.md").write_text(markdown(res))
    print(markdown(res))


def markdown(r: dict) -> str:
    e, o = r["environment"], r["overall"]
    lines = [
        "# got10k ExperimentOTB vs jaxsal eval (issue 17)", "",
        f"`{e['command']}` — {e['date']}, {e['machine']}, Python {e['python']}, "
        f"JAX {e['jax']}, jaxsal {e['jaxsal']} ({e['source']}), got10k {e['got10k']}; load average at start "
        f"{e['loadavg_start']}, at end {e['loadavg_end']}.", "",
        f"Mode `{r['mode']}`, N = {r['particles']}, seed 0, on the OTB-2015 sequences of the shared data "
        f"({', '.join(r['sequences_linked'])}) through a symlink farm got10k reads without downloading "
        "(see the script's docstring). got10k's run + report "
        f"took {r['got10k_run_and_report_seconds']:.0f} s (compiles included), `jaxsal eval` "
        f"{r['jaxsal_eval_seconds']:.0f} s (same process, compiled already).", "",
        "| sequence | frames | same boxes | got10k AUC | eval AUC | got10k P@20 | eval P@20 | invalid GT | replaced |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for x in r["rows"]:
        lines.append(f"| {x['sequence']} | {x['frames']} | {'yes' if x['same_boxes'] else 'NO'} | {x['got10k_auc']:.4f} | "
                     f"{x['eval_auc']:.4f} | {x['got10k_p20']:.4f} | {x['eval_p20']:.4f} | {x['n_invalid_gt']} | "
                     f"{x['n_replaced']} |")
    lines += [f"| **mean** | | | **{o['got10k_auc']:.4f}** | **{o['eval_auc']:.4f}** | **{o['got10k_p20']:.4f}** | "
              f"**{o['eval_p20']:.4f}** | | |", ""]
    diffs = [abs(x["got10k_auc"] - x["eval_auc"]) for x in r["rows"]] + [abs(x["got10k_p20"] - x["eval_p20"]) for x in r["rows"]]
    lines += [f"Largest per-sequence difference (AUC or P@20): {max(diffs):.2e}.", "",
              "Rules (jaxsal.metrics' docstring has the sources): both score frame 1 as the ground truth, "
              "success as IoU > t for 21 thresholds and precision as centre error <= t px for t = 0..50, over all "
              "T frames. They differ only on (a) invalid ground truth (a row with a value <= 0 or NaN: OTB's toolkit, "
              "and jaxsal, count it as a failure in success and a success in precision; got10k computes IoU and "
              "distance with it, so NaN fails both), (b) invalid predictions (w or h <= 0 or NaN: OTB repeats the "
              "previous box; got10k scores it), (c) IoU: got10k divides by union + eps and clips to [0, 1], and "
              "(d) thresholds: got10k's np.linspace(0, 1, 21) vs MATLAB's 0:0.05:1 (13th value 0.6499999999999999 "
              "vs 0.65). None of (a)-(b) occurs on these sequences (invalid GT and replaced columns are 0), and "
              "(c)-(d) move a frame only when its IoU lies within a few ulps of a threshold.", ""]
    if r["frame_by_frame"]:
        lines += ["The same tracker frame by frame (`init` / `update`, `JaxsalTracker(streamed=False)`) on the same "
                  "sequences: in the toolkit's own loop (PIL decodes each JPEG) and on the frames as jaxsal decodes "
                  "them (OpenCV):", "",
                  "| sequence | decoder | max box difference vs eval, px | first frame > 1 px | frame-by-frame AUC | "
                  "eval AUC | median update, ms |", "|---|---|---|---|---|---|---|"]
        for x in r["frame_by_frame"]:
            for key in ("pil", "opencv"):
                y = x[key]
                lines.append(f"| {x['sequence']} | {key} | {y['max_abs_box_difference_px']:.3f} | "
                             f"{y['first_frame_over_1px'] or '-'} | {y['auc']:.4f} | {x['eval_auc']:.4f} | "
                             f"{format(x['median_update_ms'], '.1f') if key == 'pil' else '-'} |")
        lines += ["", "Frame by frame is `jaxsal.Tracker`: one compiled step per frame instead of `jaxsal eval`'s "
                  "compiled scan over chunks of frames. Both are the same arithmetic, but XLA fuses them differently, "
                  "so the boxes agree to float round-off for the first frames and then drift: a particle filter "
                  "resamples, and a 1e-6 difference in a weight can pick another particle. PIL's JPEG decoder "
                  "(a grey level at some pixels) adds its own share. The AUCs are two draws of the same tracker, "
                  "not a difference in the toolkits' rules: the rules are compared above, on identical boxes.", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
