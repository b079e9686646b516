"""Does a change that moves boxes by round-off lose accuracy? ``jaxsal eval`` of a preset here and at a base commit (issue 15's rule).

A change that is not bit for bit the same (another summation order, another
fusion of the same arithmetic) sends a particle filter's boxes elsewhere
after a few frames, like another seed would. Issue 15 accepts such a change
when the mean AUC over the real targets stays within 0.005. This runs
``jaxsal eval`` of ``--preset`` (default ``full``, at its cross-validated
parameters) on every target of ``../shared/data/otb`` for each of ``--seeds``,
in a git worktree of ``--base`` and in this tree (the two trees' runs side by
side, one process each, each with its own compilation cache), and reports the
mean AUC of each seed, the mean over seeds and its change, and per target.

    .venv/bin/python experiments/ab_accuracy.py --base c24e62a --name ab_accuracy_image

Writes experiments/results/NAME.{md,json}.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
DATA = ROOT.parent / "shared" / "data" / "otb"


def _evals(tree: Path, preset: str, seeds: list[int], work: Path, xla_flags: str | None = None) -> subprocess.Popen:
    """One process that runs ``jaxsal eval`` of ``tree`` for every seed in turn (its own compile cache;
    ``xla_flags``: its ``XLA_FLAGS``, else the command's own)."""
    cmds = []
    for s in seeds:
        cmds.append(f"{sys.executable} -m jaxsal.cli eval {DATA} --mode {preset} --seed {s} --results {work / f's{s}'}"
                    f" > {work / f's{s}.log'} 2>&1")
    env = dict(os.environ, PYTHONPATH=str(tree / "src"), JAXSAL_CACHE=str(work / "cache"), PYTHONWARNINGS="ignore")
    env.pop("XLA_FLAGS", None)
    if xla_flags is not None:
        env["XLA_FLAGS"] = xla_flags
    work.mkdir(parents=True, exist_ok=True)
    return subprocess.Popen(" && ".join(cmds), shell=True, env=env, cwd=work)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", required=True, help="the commit to compare this tree against")
    ap.add_argument("--preset", default="full")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--name", default="ab_accuracy")
    ap.add_argument("--note", default="", help="what the change is (one line, into the results file)")
    ap.add_argument("--base-xla-flags", help="XLA_FLAGS of the base side (e.g. the small-loop bound at XLA's default, "
                    "1024, to measure jaxsal.xla_flags.apply() itself with --base HEAD)")
    args = ap.parse_args()
    sys.path.insert(0, str(HERE))
    import _machine
    import numpy as np

    git = lambda *a: subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()  # noqa: E731
    base, this = git("rev-parse", "--short", args.base), _machine.source()
    t0, load0 = time.time(), os.getloadavg()
    res = {}
    with tempfile.TemporaryDirectory() as td:
        wt = Path(td) / "base"
        git("worktree", "add", "--detach", str(wt), base)
        try:
            procs = {"base": _evals(wt, args.preset, args.seeds, Path(td) / "run-base", args.base_xla_flags),
                     "this": _evals(ROOT, args.preset, args.seeds, Path(td) / "run-this")}
            for side, p in procs.items():
                if p.wait() != 0:
                    logs = sorted((Path(td) / f"run-{side}").glob("*.log"))
                    raise RuntimeError(f"{side}: jaxsal eval failed: " + (logs[-1].read_text()[-3000:] if logs else "no log"))
            for side in procs:
                res[side] = {}
                for s in args.seeds:
                    rep = json.loads((Path(td) / f"run-{side}" / f"s{s}" / "report.json").read_text())
                    per = rep["trackers"][f"jaxsal-{args.preset}"]["per_sequence"]
                    res[side][s] = {name: float(ev["auc"]) for name, ev in per.items()}
        finally:
            git("worktree", "remove", "--force", str(wt))
    targets = sorted(res["base"][args.seeds[0]])
    mean = {side: {s: float(np.mean([res[side][s][t] for t in targets])) for s in args.seeds} for side in res}
    over = {side: float(np.mean(list(mean[side].values()))) for side in res}
    change = over["this"] - over["base"]
    if args.base_xla_flags is not None:
        base = f"{base} with XLA_FLAGS={args.base_xla_flags}"
    doc = {"command": "python experiments/ab_accuracy.py " + shlex.join(sys.argv[1:]), "note": args.note, "base": base,
           "this": this, "preset": args.preset, "seeds": args.seeds, "machine": f"{_machine.cpu()}, {os.cpu_count()} CPUs",
           "python": platform.python_version(), "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
           "load_start": load0, "load_end": os.getloadavg(), "seconds": time.time() - t0, "auc": res,
           "mean_auc": mean, "mean_over_seeds": over, "change": change, "within_0.005": abs(change) <= 0.005}
    out = HERE / "results"
    (out / f"{args.name}.json").write_text(json.dumps(doc, indent=1) + "\n")
    L = [f"# Accuracy of `{args.preset}` at {this} against {base} (issue 15: mean AUC within 0.005)", "",
         f"`{doc['command']}` on {doc['machine']}, Python {doc['python']}, {doc['date']}; "
         f"{doc['seconds'] / 60:.0f} min; load average {load0[0]:.2f} at the start, {doc['load_end'][0]:.2f} at the end.", ""]
    if args.note:
        L += [args.note, ""]
    L += [f"`jaxsal eval` of preset `{args.preset}` (its cross-validated parameters, N = 256) on all {len(targets)} targets of "
          "`../shared/data/otb`, per seed; mean AUC over the targets:", "",
          "| seed | " + f"{base} | {this} | change |", "|---|---|---|---|"]
    for s in args.seeds:
        L.append(f"| {s} | {mean['base'][s]:.4f} | {mean['this'][s]:.4f} | {mean['this'][s] - mean['base'][s]:+.4f} |")
    L += [f"| **mean** | **{over['base']:.4f}** | **{over['this']:.4f}** | **{change:+.4f}** "
          f"({'within' if doc['within_0.005'] else 'not within'} 0.005) |", "",
          "Per target, mean AUC over the seeds:", "", f"| target | {base} | {this} | change |", "|---|---|---|---|"]
    for t in targets:
        a = float(np.mean([res["base"][s][t] for s in args.seeds]))
        b = float(np.mean([res["this"][s][t] for s in args.seeds]))
        L.append(f"| {t} | {a:.3f} | {b:.3f} | {b - a:+.3f} |")
    (out / f"{args.name}.md").write_text("\n".join(L) + "\n")
    print("\n".join(L[:12 + len(args.seeds)]), flush=True)


if __name__ == "__main__":
    main()
