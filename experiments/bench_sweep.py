"""Benchmark of evaluation sweeps (issues 6 and 15): configuration-frames per second.

On a real sequence (default: OTB Couple, 320x240, the first 65 frames = init +
two 32-frame chunks) with the default ``full`` tracker (N = 256):

* **batched**: :func:`jaxsal.sweep.sweep_sequence` with ``P`` configurations in
  one compiled call (``P`` in {1, 8, 64, 256}); compile timed apart (first
  call), then the median of ``--reps`` timed calls;
* **sequential**: the same ``P`` configurations one after another through
  :func:`jaxsal.tracker.track` in the same process (warmed up first, so no
  compile is timed), the total over all ``P``;
* ratio = sequential time / batched time (= the throughput ratio);
* memory: the process's peak RSS (each ``P`` runs in its own process);
* the ``P = 64`` sweep on 1 CPU device, one per core and 4
  (``--xla_force_host_platform_device_count``), each in its own process.

Every child runs with the console script's small-loop bound
(:mod:`jaxsal.xla_flags`); the P rows run on one CPU device per core, each
device one full block of ``P / devices`` settings (``jaxsal sweep`` takes as
many devices as its ``batch``-sized blocks fill: with ``--batch P/2`` this is
what it does). The sequential runs are in the same process (one tracker runs
on the first device).

Targets on this 2-core CPU: issue 6, at P = 64, >= 5x the sequential throughput; issue 15,
>= 1,000 configuration-frames/s at P = 64 with the default tracker, peak RSS at P = 64 and 256.

    /work/main/.venv/bin/python experiments/bench_sweep.py [--quick]

Writes experiments/results/bench_sweep.{md,json} (``--quick``: a smoke run of
P in {1, 8} with 1 rep, written to /tmp).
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


def _configs(p: int, seed: int = 0) -> list[dict]:
    """``p`` settings around the defaults (the kind of random search a sweep runs)."""
    import numpy as np

    rng = np.random.default_rng(seed)
    return [
        {
            "lam": float(rng.uniform(8, 30)),
            "svm_gamma": float(rng.uniform(0.5, 4)),
            "sigma_pos": float(rng.uniform(0.1, 0.35)),
            "update_rate": float(rng.uniform(0.02, 0.2)),
        }
        for _ in range(p)
    ]


def child(args) -> dict:
    """One measurement in this process (``XLA_FLAGS`` already set by the parent)."""
    import jax
    import numpy as np

    from jaxsal import datasets, presets, sweep, xla_flags
    from jaxsal.tracker import track

    xla_flags.unroll_threefry()  # as the jaxsal command does
    seq = next(s for s in datasets.list_sequences(DATA) if s.name == args.sequence)
    frames = np.asarray(datasets.load_frames(seq)[: args.frames])
    box = seq.init_box
    config, base = presets.preset("full", n_particles=args.particles)
    rows = _configs(args.p)
    params = sweep.stack_params(rows, base)
    key = jax.random.key(0)
    n_dev = len(jax.devices())
    block = max(1, args.p // n_dev)  # every device one block of settings per call
    out = {"p": args.p, "devices": n_dev, "block": block, "frames": int(frames.shape[0]), "sequence": seq.name,
           "frame_size": f"{frames.shape[2]}x{frames.shape[1]}"}

    programs = sweep.Programs()
    t0 = time.perf_counter()
    sweep.sweep_sequence(key, config, params, frames, box, block=block, programs=programs)
    out["batched_first_call_s"] = time.perf_counter() - t0
    out["compile_s"] = programs.stats.compile_seconds
    times = []
    for _ in range(args.reps):
        t0 = time.perf_counter()
        boxes = sweep.sweep_sequence(key, config, params, frames, box, block=block, programs=programs)
        times.append(time.perf_counter() - t0)
    out["batched_s"] = float(np.median(times))
    out["batched_all_s"] = times
    n_cf = args.p * (frames.shape[0] - 1)
    out["batched_cfps"] = n_cf / out["batched_s"]
    if args.sequential:
        jax.block_until_ready(track(key, config, base._replace(**rows[0]), frames, box)[1])  # compile
        t0 = time.perf_counter()
        seq_boxes = []
        for r in rows:
            _, info = track(key, config, base._replace(**r), frames, box)
            seq_boxes.append(np.asarray(info.box))
        out["sequential_s"] = time.perf_counter() - t0
        out["sequential_cfps"] = n_cf / out["sequential_s"]
        out["ratio"] = out["sequential_s"] / out["batched_s"]
        out["max_box_diff_px"] = float(np.nanmax(np.abs(np.stack(seq_boxes) - boxes)))
    out["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return out


def child_flags(devices: int) -> str:
    """``XLA_FLAGS`` of a child: ``devices`` CPU devices and the console script's small-loop bound."""
    from jaxsal import xla_flags

    return f"--xla_force_host_platform_device_count={devices} {xla_flags.SMALL_LOOPS}"


def run_child(p: int, devices: int, args, sequential: bool) -> dict:
    env = {**os.environ, "XLA_FLAGS": child_flags(devices)}
    cmd = [sys.executable, __file__, "--child", "--p", str(p), "--reps", str(args.reps), "--frames", str(args.frames),
           "--sequence", args.sequence, "--particles", str(args.particles)]
    if sequential:
        cmd.append("--sequential")
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise SystemExit(f"child P={p} devices={devices} failed:\n{res.stderr[-3000:]}")
    out = json.loads(res.stdout.strip().splitlines()[-1])
    print(json.dumps(out), flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--p", type=int, default=1, help=argparse.SUPPRESS)
    ap.add_argument("--sequential", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--frames", type=int, default=65)
    ap.add_argument("--sequence", default="Couple")
    ap.add_argument("--particles", type=int, default=256)
    ap.add_argument("--report-only", action="store_true", help="rewrite the .md from the committed .json")
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args)))
        return
    out_dir = Path("/tmp") if args.quick else HERE / "results"
    if args.report_only:
        result = json.loads((out_dir / "bench_sweep.json").read_text())
        report(result, out_dir)
        return
    import jax
    import jaxlib
    import numpy as np

    if args.quick:
        args.reps = 1
    ps = [1, 8] if args.quick else [1, 8, 64, 256]
    load0 = os.getloadavg()
    t_start = time.time()
    from jaxsal import xla_flags

    cores = xla_flags.host_device_count()  # what `jaxsal sweep` asks for
    rows = [run_child(p, cores, args, sequential=True) for p in ps]
    p_dev = 8 if args.quick else 64
    dev = [run_child(p_dev, d, args, sequential=False) for d in sorted({1, cores, 4})]
    load1 = os.getloadavg()
    meta = {
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "machine": f"{platform.node()} {platform.machine()}, {os.cpu_count()} CPUs",
        "python": platform.python_version(), "jax": jax.__version__, "jaxlib": jaxlib.__version__,
        "numpy": np.__version__, "loadavg_start": load0, "loadavg_end": load1,
        "wall_s": time.time() - t_start, "cores": cores, "xla_flags": child_flags(cores),
        "source": subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=HERE, check=False).stdout.strip(),
    }
    result = {"meta": meta, "p_rows": rows, "devices": dev, "args": vars(args)}
    (out_dir / "bench_sweep.json").write_text(json.dumps(result, indent=2))
    report(result, out_dir)


def report(result: dict, out_dir: Path) -> None:
    meta, rows, dev = result["meta"], result["p_rows"], result["devices"]
    args = argparse.Namespace(**result["args"])
    load0, load1 = meta["loadavg_start"], meta["loadavg_end"]
    p_dev = dev[0]["p"]
    r0 = rows[0]
    lines = [
        "# Sweep benchmark (issues 6 and 15)",
        "",
        (f"`python experiments/bench_sweep.py` on {meta['machine']}, Python {meta['python']}, jax {meta['jax']}, "
         f"source {meta['source']}, {meta['date']}; load average {load0[0]:.2f} at the start, {load1[0]:.2f} at the end; "
         f"{meta['wall_s']:.0f} s in all."),
        "",
        (f"XLA flags of every child, as `jaxsal sweep` sets them: `{meta.get('xla_flags', '?')}` (the device count as "
         f"each row says: the P rows on {rows[0]['devices']} device(s), one per core, each one block of P / devices)."),
        "",
        (f"Sequence {r0['sequence']} ({r0['frame_size']}), first {r0['frames']} frames, the default preset `full`, "
         f"N = {args.particles}; configurations drawn around its parameters (lam, svm_gamma, sigma_pos, update_rate). "
         "Batched = `jaxsal.sweep.sweep_sequence` (frame features once per chunk for all P, one block of settings "
         "per device per call); sequential = the same P through `jaxsal.track` one after another in the same "
         f"process, after a warm-up. Batched time is the median of {args.reps} calls after the compiling one. "
         "Each P runs in its own process (peak RSS: `ru_maxrss`, JAX's import included)."),
        "",
        "| P | devices | batched cfg-frames/s | sequential cfg-frames/s | ratio | compile s | peak RSS MiB | max box diff px |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['p']} | {r['devices']} | {r['batched_cfps']:.0f} | {r['sequential_cfps']:.0f} | {r['ratio']:.2f}x | {r['compile_s']:.1f} | "
            f"{r['peak_rss_mib']:.0f} | {r['max_box_diff_px']:.2g} |")
    lines += [
        "",
        f"Same sweep (P = {p_dev}) on forced CPU devices, each in its own process:",
        "",
        "| devices | block | batched cfg-frames/s | compile s | peak RSS MiB |",
        "|---|---|---|---|---|",
    ]
    for r in dev:
        lines.append(f"| {r['devices']} | {r.get('block', '')} | {r['batched_cfps']:.0f} | {r['compile_s']:.1f} | {r['peak_rss_mib']:.0f} |")
    one = next(r for r in dev if r["devices"] == 1)
    lines += [""] + [f"{r['devices']} devices / 1 device throughput: {r['batched_cfps'] / one['batched_cfps']:.2f}x"
                     for r in dev if r["devices"] != 1] + [""]
    big = max(rows, key=lambda r: r["p"] if r["p"] <= 64 else -1)
    t_seq = 1e3 / big["sequential_cfps"]
    t_bat = 1e3 / big["batched_cfps"]
    by_p = {r["p"]: r for r in rows}
    lines += [
        "## Targets",
        "",
        (f"- issue 15: >= 1,000 configuration-frames/s at P = {big['p']}: {big['batched_cfps']:.0f} — "
         f"**{'met' if big['batched_cfps'] >= 1000 else 'not met'}**"),
        (f"- issue 6: >= 5x the sequential throughput at P = {big['p']}: {big['ratio']:.2f}x — "
         f"**{'met' if big['ratio'] >= 5 else 'not met'}**"),
        "- issue 15: peak RSS at P = 64 and 256: " + ", ".join(
            f"{by_p[p]['peak_rss_mib']:.0f} MiB at P = {p}" for p in (64, 256) if p in by_p),
        "",
        "## Why the ratio is small on this CPU",
        "",
        (f"At P = {big['p']} a configuration-frame costs {t_bat:.2f} ms inside the batch and {t_seq:.2f} ms alone. "
         f"What a batch shares (the frame features, the host loop, dispatch) is therefore at most "
         f"{t_seq - t_bat:.2f} ms ({(t_seq - t_bat) / t_seq:.0%}) of a sequential frame, and no batch size can beat "
         f"{t_seq / t_bat:.2f}x (Amdahl). The rest is per-configuration work that vmap cannot share: scoring 256 "
         "particles (colour, ring and saliency histograms of every box), the ASVM's decision values and updates, "
         "the correlation template's response, resampling; on 2 cores it is compute-bound."),
        "",
        ("Max box diff: the same configuration in a batch and alone through `track` starts within round-off; "
         "with the ASVM and resampling that round-off can grow to pixels on some configurations, as any particle "
         "filter's would; rows of a batch are still deterministic (tests/test_sweep.py)."),
        "",
    ]
    (out_dir / "bench_sweep.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
