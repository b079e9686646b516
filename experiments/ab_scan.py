"""A/B of the particle step against an earlier commit: scan time per frame and the boxes, alternating processes.

For a change that should keep every box and make the step faster, this runs
the kernel's ``scan`` (the public :func:`jaxsal.kernel.build`, precomputed
features, 3 chunks of 32 DragonBaby frames at 640x360, N = 256) of each
preset in child processes that alternate between this tree and a git
worktree of ``--base`` (made under a temporary folder, removed afterwards):
``--pairs`` pairs, the order swapped every pair, so the vm's drift hits both
alike. Each child compiles, warms up, then times ``--rounds`` passes over the
96 frames and reports the median per frame and a hash of the boxes.

    .venv/bin/python experiments/ab_scan.py --base 499a846 --presets fused,color,saliency

Writes experiments/results/ab_scan.{md,json}.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
OUT = HERE / "results" / "ab_scan"


def child(presets_: list[str], rounds: int) -> dict:
    import _scan_ab
    import jax
    import numpy as np

    import jaxsal

    seq, frames = _scan_ab.load()
    out = {"jaxsal_file": jaxsal.__file__}
    for mode in presets_:
        s = _scan_ab.setup(mode, seq, frames)
        scan = jax.jit(s.kernel.scan)
        boxes = _scan_ab.run(scan, s)  # compile + warm-up
        _scan_ab.run(scan, s)
        times = []
        for _ in range(rounds):
            t = time.perf_counter()
            _scan_ab.run(scan, s)
            times.append((time.perf_counter() - t) / _scan_ab.FRAMES)
        out[mode] = {"ms_per_frame": 1e3 * float(np.median(times)), "boxes_sha1": _scan_ab.sha1(boxes)}
    return out


def _small_loops() -> str:
    """The small-loop flag as the jaxsal command sets it (this tree's jaxsal; the children may import another)."""
    from jaxsal import xla_flags

    return xla_flags.SMALL_LOOPS


def _child_run(src: Path, presets_: list[str], rounds: int) -> dict:
    env = dict(os.environ, XLA_FLAGS=_small_loops(), PYTHONPATH=str(src / "src"), PYTHONWARNINGS="ignore")
    p = subprocess.run([sys.executable, __file__, "--child", ",".join(presets_), "--rounds", str(rounds)],
                       env=env, capture_output=True, text=True, cwd=ROOT)
    if p.returncode != 0:
        raise RuntimeError(p.stderr[-3000:])
    res = json.loads(p.stdout.strip().splitlines()[-1])
    if not res["jaxsal_file"].startswith(str(src)):
        raise RuntimeError(f"the child imported {res['jaxsal_file']}, not the tree under {src}")
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", help="the commit to compare this tree against")
    ap.add_argument("--presets", default="fused,color,saliency,full")
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--child")
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args.child.split(","), args.rounds)))
        return
    if not args.base:
        ap.error("--base is required")
    sys.path.insert(0, str(HERE))
    import _machine
    import numpy as np

    git = lambda *a: subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()  # noqa: E731
    base = git("rev-parse", "--short", args.base)
    head = _machine.source()
    presets_ = args.presets.split(",")
    t0, load0 = time.perf_counter(), round(os.getloadavg()[0], 2)
    runs = {"base": [], "this": []}
    with tempfile.TemporaryDirectory() as td:
        wt = Path(td) / "base"
        git("worktree", "add", "--detach", str(wt), base)
        try:
            for i in range(args.pairs):
                for side in (("base", "this") if i % 2 == 0 else ("this", "base")):
                    runs[side].append(_child_run(wt if side == "base" else ROOT, presets_, args.rounds))
        finally:
            git("worktree", "remove", "--force", str(wt))
    rows = {}
    for mode in presets_:
        b = [r[mode]["ms_per_frame"] for r in runs["base"]]
        t = [r[mode]["ms_per_frame"] for r in runs["this"]]
        rows[mode] = {"base_ms": b, "this_ms": t, "ratio": float(np.median(b) / np.median(t)),
                      "boxes_equal": len({r[mode]["boxes_sha1"] for r in runs["base"] + runs["this"]}) == 1}
    res = {"command": "python experiments/ab_scan.py " + " ".join(sys.argv[1:]), "base": base, "this": head,
           "machine": f"{_machine.cpu()}, {os.cpu_count()} CPUs", "python": platform.python_version(),
           "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"), "load_start": load0,
           "load_end": round(os.getloadavg()[0], 2), "seconds": time.perf_counter() - t0, "rows": rows, "runs": runs}
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.with_suffix(".json").write_text(json.dumps(res, indent=1))
    L = ["# Particle step A/B against an earlier commit\n",
         f"`{res['command']}` on {res['machine']}, Python {res['python']}, {res['date']}; load average {load0} at the "
         f"start, {res['load_end']} at the end; {res['seconds']:.0f} s. Base {base}, this tree {head}. DragonBaby "
         f"640x360, N = 256, `kernel.scan` over 3 chunks of 32 frames' precomputed features, median of {args.rounds} "
         f"passes per process, {args.pairs} pairs of processes alternating; `XLA_FLAGS={_small_loops()}`.\n",
         "| preset | base ms/frame (per process) | this ms/frame (per process) | base / this (medians) | boxes |",
         "|---|---|---|---|---|"]
    for mode, r in rows.items():
        L.append(f"| {mode} | {', '.join(f'{x:.2f}' for x in r['base_ms'])} | {', '.join(f'{x:.2f}' for x in r['this_ms'])} "
                 f"| {r['ratio']:.2f}x | {'bit for bit the same' if r['boxes_equal'] else '**differ**'} |")
    OUT.with_suffix(".md").write_text("\n".join(L) + "\n")
    print("\n".join(L))


if __name__ == "__main__":
    main()
