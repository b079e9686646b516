"""Benchmark of the gradient search (issue 16): what a forward-and-backward frame costs, and its memory.

1. **Relative cost** on a real sequence (default OTB Couple, 320x240, first
   120 frames), preset ``--mode`` (default ``color``) at N = ``--particles``
   (default 64), ``S = --starts`` settings at once (default 4):

   * forward: :func:`jaxsal.sweep.sweep_sequence` with the ``S`` settings in one
     block (what ``jaxsal sweep`` and the search's scoring run; frame features
     per chunk included);
   * gradient: the search's compiled program, :func:`jaxsal.tune.loss.build`'s
     ``value_and_grad`` over the ``S`` starts (features computed once and kept,
     as the search keeps them across steps; their one-off cost is reported apart);
   * ratio = gradient time per start-frame / forward time per config-frame:
     the price of a gradient frame in forward frames (``experiments/tune_vs_random.py``
     converts budgets with it). Compile time apart; median of ``--reps`` calls.

2. **Memory** of one gradient through a 500-frame sequence at N = 256 (OTB
   Girl, 128x96, 500 frames; ``color``): XLA's ``memory_analysis()`` of the
   compiled program with per-step rematerialisation (``jax.checkpoint``, what
   the search runs) and without (compiled only, never run), and the peak RSS
   of a process that runs the checkpointed gradient once.

    /work/main/.venv/bin/python experiments/bench_tune.py [--quick]

Writes experiments/results/bench_tune.{md,json} (``--quick``: 24 frames, 1 rep,
a 100-frame memory run, written to /tmp).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
DATA = HERE.parent.parent / "shared" / "data" / "otb"
NAMES = ("lam", "lam_ring", "sigma_pos", "sigma_scale", "sigma_aspect", "velocity")


def _sequence(name, frames):
    import numpy as np

    from jaxsal import datasets

    seq = next(s for s in datasets.list_sequences(DATA) if s.name == name)
    return seq, np.asarray(datasets.load_frames(seq)[:frames]), np.asarray(seq.groundtruth[:frames], np.float32)


def _starts(base, s):
    from jaxsal.tune import random_starts

    return random_starts(0, base, NAMES, s)


def cost_child(args) -> dict:
    import jax
    import numpy as np

    from jaxsal import presets, sweep
    from jaxsal.params import stack_params
    from jaxsal.tune import encode, loss

    seq, frames, gt = _sequence(args.sequence, args.frames)
    config, base = presets.preset(args.mode, n_particles=args.particles)
    x = _starts(base, args.starts)
    rows = [dict(zip(NAMES, r.tolist())) for r in x]
    params = stack_params(rows, base)
    key = jax.random.key(0)
    n_cf = args.starts * (frames.shape[0] - 1)

    def timed(fn, reps):
        t0 = time.perf_counter()
        out = fn()
        first = time.perf_counter() - t0
        times = []
        for _ in range(reps):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        return out, first, float(np.median(times))

    programs = sweep.Programs()  # compiled once, reused by the timed calls
    fwd_boxes, fwd_first, fwd_t = timed(lambda: sweep.sweep_sequence(key, config, params, frames, seq.init_box, block=args.starts,
                                                                     programs=programs), args.reps)

    fw = loss.build(config, frames.shape[1:3], NAMES)
    prob = loss.problem(frames, gt)
    feat_prog = jax.jit(fw.features)
    grad_prog = jax.jit(fw.value_and_grad)
    u = encode(NAMES, x)
    kd = jax.random.key_data(key)
    base32 = base.as_arrays()
    feats, feat_first, feat_t = timed(lambda: jax.block_until_ready(feat_prog(base32, prob.frames)), args.reps)
    t0 = time.perf_counter()
    compiled = grad_prog.lower(u, kd, base32, feats, prob).compile()
    grad_compile = time.perf_counter() - t0
    (out, _, grad_t) = timed(lambda: jax.block_until_ready(compiled(u, kd, base32, feats, prob)), args.reps)
    (_, boxes), grad = out
    return {
        "sequence": seq.name, "frame_size": f"{frames.shape[2]}x{frames.shape[1]}", "frames": int(frames.shape[0]),
        "mode": args.mode, "particles": args.particles, "starts": args.starts, "names": list(NAMES),
        "forward_first_call_s": fwd_first, "forward_s": fwd_t, "forward_ms_per_config_frame": 1e3 * fwd_t / n_cf,
        "features_s": feat_t, "gradient_compile_s": grad_compile, "gradient_s": grad_t,
        "gradient_ms_per_start_frame": 1e3 * grad_t / n_cf,
        "ratio": grad_t / fwd_t, "ratio_with_features": (grad_t + feat_t) / fwd_t,
        "max_box_diff_px": float(np.nanmax(np.abs(np.asarray(boxes, np.float64) - fwd_boxes))),
        "gradient_finite": bool(np.all(np.isfinite(np.asarray(grad)))),
    }


def memory_child(args) -> dict:
    import jax
    import numpy as np

    from jaxsal import presets
    from jaxsal.tune import encode, loss

    seq, frames, gt = _sequence(args.sequence, args.frames)
    config, base = presets.preset(args.mode, n_particles=args.particles)
    fw = loss.build(config, frames.shape[1:3], NAMES, remat=not args.no_remat)
    prob = loss.problem(frames, gt)
    base32 = base.as_arrays()
    feats = jax.block_until_ready(jax.jit(fw.features)(base32, prob.frames))
    u = encode(NAMES, _starts(base, 1))
    kd = jax.random.key_data(jax.random.key(0))
    t0 = time.perf_counter()
    compiled = jax.jit(fw.value_and_grad).lower(u, kd, base32, feats, prob).compile()
    compile_s = time.perf_counter() - t0
    m = compiled.memory_analysis()
    mib = lambda b: float(b) / 2**20  # noqa: E731
    out = {"sequence": seq.name, "frame_size": f"{frames.shape[2]}x{frames.shape[1]}", "frames": int(frames.shape[0]),
           "particles": args.particles, "remat": not args.no_remat, "compile_s": compile_s,
           "argument_mib": mib(m.argument_size_in_bytes), "output_mib": mib(m.output_size_in_bytes),
           "temp_mib": mib(m.temp_size_in_bytes),
           "features_mib": mib(sum(a.nbytes for a in jax.tree_util.tree_leaves(feats)))}
    if args.run:
        rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        t0 = time.perf_counter()
        (value, _), grad = jax.block_until_ready(compiled(u, kd, base32, feats, prob))
        out.update(run_s=time.perf_counter() - t0, peak_rss_mib=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                   rss_before_run_mib=rss0, loss=float(value[0]), grad=dict(zip(NAMES, map(float, np.asarray(grad)[0]))))
    return out


def _spawn(argv) -> dict:
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    p = subprocess.run([sys.executable, __file__, *argv], capture_output=True, text=True, env=env)
    if p.returncode != 0:
        raise RuntimeError(f"child {argv} failed:\n{p.stderr[-3000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--child", choices=("cost", "memory"))
    ap.add_argument("--sequence", default="Couple")
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--mode", default="color")
    ap.add_argument("--particles", type=int, default=64)
    ap.add_argument("--starts", type=int, default=4)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--no-remat", action="store_true")
    ap.add_argument("--run", action="store_true")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    if args.child:
        print(json.dumps((cost_child if args.child == "cost" else memory_child)(args)))
        return

    import jax

    quick = args.quick
    frames = 24 if quick else args.frames
    reps = 1 if quick else args.reps
    mem_frames = 100 if quick else 500
    load0 = os.getloadavg()[0]
    common = ["--mode", args.mode, "--particles", str(args.particles), "--starts", str(args.starts)]
    costs = [_spawn(["--child", "cost", "--sequence", args.sequence, "--frames", str(frames), "--reps", str(reps), *common])]
    if not quick:  # fused, for reference
        costs.append(_spawn(["--child", "cost", "--sequence", args.sequence, "--frames", str(frames), "--reps", str(reps),
                             "--mode", "fused", "--particles", str(args.particles), "--starts", str(args.starts)]))
    mem = [_spawn(["--child", "memory", "--sequence", "Girl", "--frames", str(mem_frames), "--particles", "256", "--run"]),
           _spawn(["--child", "memory", "--sequence", "Girl", "--frames", str(mem_frames), "--particles", "256", "--no-remat", "--run"])]
    load1 = os.getloadavg()[0]
    try:
        rev = subprocess.run(["git", "-C", str(HERE), "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    except OSError:
        rev = "?"
    doc = {"machine": f"{platform.node()} {platform.machine()}, {os.cpu_count()} CPUs", "python": platform.python_version(),
           "jax": jax.__version__, "source": rev, "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
           "load_start": load0, "load_end": load1, "cost": costs, "memory": mem}
    out = Path(args.out) if args.out else (Path("/tmp") if quick else HERE / "results")
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_tune.json").write_text(json.dumps(doc, indent=1) + "\n")
    lines = [
        "# Gradient-search benchmark (issue 16)", "",
        f"`python experiments/bench_tune.py` on {doc['machine']}, Python {doc['python']}, jax {doc['jax']}, source "
        f"{rev} (+ working tree), {doc['date']}; load average {load0:.2f} at the start, {load1:.2f} at the end "
        "(other experiments shared the 2 cores: absolute times are noisy, the ratios were measured in one process each).", "",
        "## What a forward-and-backward frame costs", "",
        f"Sequence {costs[0]['sequence']} ({costs[0]['frame_size']}), first {costs[0]['frames']} frames, N = {costs[0]['particles']}, "
        f"S = {costs[0]['starts']} settings at once, tuning {', '.join(NAMES)}. Forward = `jaxsal.sweep.sweep_sequence` "
        "(one block of S, frame features per chunk included); gradient = the search's program (value and gradient of the "
        "DIoU loss over the S starts, per-step `jax.checkpoint`, features computed once and kept). Median of "
        f"{reps} calls after the compiling one.", "",
        "| mode | forward ms / cfg-frame | gradient ms / start-frame | ratio | ratio incl. one feature pass | gradient compile s | max box diff px | grad finite |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c in costs:
        lines.append(f"| {c['mode']} | {c['forward_ms_per_config_frame']:.2f} | {c['gradient_ms_per_start_frame']:.2f} | "
                     f"{c['ratio']:.2f}x | {c['ratio_with_features']:.2f}x | {c['gradient_compile_s']:.0f} | "
                     f"{c['max_box_diff_px']:.2g} | {c['gradient_finite']} |")
    m_r, m_n = mem
    lines += [
        "", f"The search counts a gradient frame as **{costs[0]['ratio']:.2f}** forward frames ({costs[0]['mode']}). "
        "Max box diff: the gradient program's own forward boxes against the sweep's for the same settings and key.", "",
        "## Memory of one gradient through a long sequence", "",
        f"OTB {m_r['sequence']} ({m_r['frame_size']}), {m_r['frames']} frames, N = {m_r['particles']}, `color`, one start. "
        "XLA's `memory_analysis()` of the compiled gradient program; the checkpointed one also run once in its own process.", "",
        "| per-step jax.checkpoint | XLA temporaries MiB | arguments MiB | frame features MiB | compile s | run s | peak RSS MiB |",
        "|---|---|---|---|---|---|---|",
        f"| yes (the search) | {m_r['temp_mib']:.0f} | {m_r['argument_mib']:.0f} | {m_r['features_mib']:.0f} | {m_r['compile_s']:.0f} | "
        f"{m_r.get('run_s', float('nan')):.1f} | {m_r.get('peak_rss_mib', float('nan')):.0f} |",
        f"| no | {m_n['temp_mib']:.0f} | {m_n['argument_mib']:.0f} | {m_n['features_mib']:.0f} | {m_n['compile_s']:.0f} | "
        f"{m_n.get('run_s', float('nan')):.1f} | {m_n.get('peak_rss_mib', float('nan')):.0f} |",
        "", f"Checkpointing cuts the gradient's working memory {m_n['temp_mib'] / max(m_r['temp_mib'], 1e-9):.1f}x: what is kept per "
        "frame is the step's carry (particles, weights, models, the last intensity map), and each step's internals are "
        "recomputed once in the backward pass.",
    ]
    (out / "bench_tune.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
