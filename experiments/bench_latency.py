"""Frame-by-frame latency of ``jaxsal.Tracker.update`` beside OpenCV CSRT's ``update()`` (GitHub issue 17).

A user's loop is ``ok, box = tracker.update(frame)`` once per frame, so what
counts is the wall time of one call, host work included, at N = 256 on real
640x360 frames (``/work/shared/data/otb/DragonBaby``, 113 frames, decoded to
BGR once before timing, so decoding is not timed). Per pass: ``init`` on
frame 0, then ``update`` on frames 1..112; pass 1 is the warm-up (it
compiles: reported as compile time), passes 2.. are timed. jaxsal and CSRT
alternate pass by pass in the same process, so a change in the machine's
load hits both. Reported: p50 / p90 / p99 / max per frame in ms of wall
time (what a caller waits) and of process CPU time (all threads: what a call
costs, the figure to trust on a loaded machine), the ratio to CSRT, and
where jaxsal's time goes: ``update``; its two compiled programs (the frame's
features, then the particle step) called directly, whose difference to
``update`` is the host overhead; each program alone; the same work fused
into one jitted program (the earlier ``Tracker``: XLA's CPU backend runs it
1.3-1.5x slower); and the checked wrapper ``jaxsal.step`` frame by frame
(the figure the issue quotes, 6.8 ms p50).

CSRT needs opencv-contrib, which lives in ``experiments/peers/.venv`` (jaxsal
installed there in editable mode), so run it with that interpreter:

    experiments/peers/.venv/bin/python experiments/bench_latency.py [--passes 6] [--quick]

Writes experiments/results/bench_latency.{md,json} (another ``--mode M``:
bench_latency.M.{md,json}; ``--quick``: 2 timed passes, written to /tmp).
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
import numpy as np

HERE = Path(__file__).resolve().parent
DATA = HERE.parent.parent / "shared" / "data" / "otb" / "DragonBaby"
N = 256
TARGET_P50_MS, TARGET_P99_MS = 5.0, 10.0


def environment() -> dict:
    import cv2
    import jax

    import jaxsal

    cpu = _machine.cpu()
    try:
        source = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=HERE, capture_output=True,
                                text=True, check=False).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "src"], cwd=HERE, capture_output=True,
                               text=True, check=False).stdout.strip()
    except OSError:
        source, dirty = "unknown", ""
    return {"date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "machine": f"{cpu}, {os.cpu_count()} CPUs ({platform.platform()})",
            "python": platform.python_version(), "jax": jax.__version__, "jaxlib_backend": jax.default_backend(),
            "numpy": np.__version__, "opencv": cv2.__version__, "jaxsal": jaxsal.__version__,
            "source": source + (" + uncommitted changes in src/" if dirty else ""),
            "loadavg_start": [round(x, 2) for x in os.getloadavg()], "cpus": os.cpu_count(), "nice": os.nice(0),
            "command": " ".join(["experiments/peers/.venv/bin/python", "experiments/bench_latency.py", *sys.argv[1:]]),
            "xla_flags": os.environ.get("XLA_FLAGS", "")}


def percentiles(ms: list[float]) -> dict:
    a = np.asarray(ms, np.float64)
    return {"n": int(a.size), "p50": round(float(np.percentile(a, 50)), 3), "p90": round(float(np.percentile(a, 90)), 3),
            "p99": round(float(np.percentile(a, 99)), 3), "max": round(float(a.max()), 3),
            "mean": round(float(a.mean()), 3)}


def load_bgr() -> tuple[np.ndarray, np.ndarray]:
    from jaxsal import datasets

    seq = datasets.load_sequence(DATA)
    rgb = datasets.load_frames(seq)
    return np.ascontiguousarray(rgb[..., ::-1]), seq.groundtruth[0] - np.array([1.0, 1.0, 0.0, 0.0])


def _clock() -> tuple[float, float]:
    """``(wall ms, process CPU ms)`` now."""
    return 1000 * time.perf_counter(), 1000 * time.process_time()


def _timed(fn) -> tuple[float, float]:
    """``(wall ms, process CPU ms)`` of ``fn()``: CPU time counts every thread of the process (XLA's
    and OpenCV's pools), so on a loaded machine it says what the call costs, the wall time what a
    caller waits."""
    c, t = time.process_time(), time.perf_counter()
    fn()
    return 1000 * (time.perf_counter() - t), 1000 * (time.process_time() - c)


def jaxsal_pass(tracker, frames, box) -> tuple[list[float], list[float]]:
    tracker.init(frames[0], box)
    wall, cpu = [], []
    for f in frames[1:]:
        w, c = _timed(lambda f=f: tracker.update(f))
        wall.append(w)
        cpu.append(c)
    return wall, cpu


def csrt_pass(frames, box) -> tuple[list[float], list[float]]:
    import cv2

    tracker = cv2.TrackerCSRT_create()
    tracker.init(frames[0], tuple(int(round(v)) for v in box))
    wall, cpu = [], []
    for f in frames[1:]:
        w, c = _timed(lambda f=f: tracker.update(f))
        wall.append(w)
        cpu.append(c)
    return wall, cpu


PARTS = ("update", "programs", "to_device", "features", "particle_step", "fused_one_program", "jaxsal_step_wrapper")


def breakdown(frames_bgr, box, mode: str, passes: int) -> dict:
    """One frame's work split apart, all parts on the same frame in the same loop iteration (so a
    change in load hits them alike), each synchronised: ``Tracker.update``; its two compiled
    programs (features, then the step) called directly with one wait at the end (the difference
    to ``update`` is the host overhead); the frame to the device; the features alone; the step
    alone; the same work fused into one jitted program (what ``Tracker`` did before: XLA's CPU
    backend runs it slower); the checked wrapper ``jaxsal.step``."""
    import jax
    import jax.numpy as jnp

    import jaxsal
    from jaxsal import opencv

    tr = jaxsal.Tracker(mode, n_particles=N)
    hw = frames_bgr.shape[1:3]
    prog = opencv.programs(tr.config, hw)

    @jax.jit
    def fused(key, params, bgr, state, frame):
        return prog.step.__wrapped__(key, params, state, prog.features.__wrapped__(params, bgr, frame, state.prev_intensity))

    order = jnp.asarray(True)
    rgb = np.ascontiguousarray(frames_bgr[..., ::-1])
    key = jax.random.key(0)
    wall = {n: [] for n in PARTS}
    cpu = {n: [] for n in PARTS}
    for r in range(passes + 1):
        tr.init(frames_bgr[0], box)
        tr.update(frames_bgr[1])
        state = wstate = tr.state
        for i, f in enumerate(frames_bgr[2:], start=2):
            marks = [_clock()]
            tr.update(f)
            marks.append(_clock())
            new_state, _, summ = prog.step(key, tr.params, state, prog.features(tr.params, order, f, state.prev_intensity))
            np.asarray(summ)
            marks.append(_clock())
            fd = jax.device_put(f).block_until_ready()
            marks.append(_clock())
            fe = jax.block_until_ready(prog.features(tr.params, order, fd, state.prev_intensity))
            marks.append(_clock())
            jax.block_until_ready(prog.step(key, tr.params, state, fe))
            marks.append(_clock())
            np.asarray(fused(key, tr.params, order, state, f)[2])
            marks.append(_clock())
            wstate, winfo = jaxsal.step(jax.random.fold_in(key, i), tr.config, tr.params, wstate, rgb[i])
            np.asarray(winfo.box)
            marks.append(_clock())
            if r:  # pass 0 compiles
                for n, m0, m1 in zip(PARTS, marks[:-1], marks[1:]):
                    wall[n].append(m1[0] - m0[0])
                    cpu[n].append(m1[1] - m0[1])
            state = new_state
    out = {name: percentiles(v) for name, v in wall.items()}
    out["host_overhead"] = percentiles(list(np.asarray(wall["update"]) - np.asarray(wall["programs"])))
    out["cpu"] = {name: percentiles(v) for name, v in cpu.items()}
    out["cpu"]["host_overhead"] = percentiles(list(np.asarray(cpu["update"]) - np.asarray(cpu["programs"])))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--passes", type=int, default=6, help="timed passes over the sequence (default 6)")
    ap.add_argument("--mode", default="full", help="jaxsal preset (default full)")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--xla-default", action="store_true",
                    help="JAX's default XLA flags, without jaxsal.xla_flags.apply() (writes bench_latency.xla_default.*)")
    args = ap.parse_args()
    passes = 2 if args.quick else args.passes
    if not args.xla_default:  # as the jaxsal command does, before JAX starts its backend
        from jaxsal import xla_flags

        xla_flags.apply()
        xla_flags.unroll_threefry()

    env = environment()
    import jaxsal

    frames, box = load_bgr()
    t = time.perf_counter()
    tracker = jaxsal.Tracker(args.mode, n_particles=N)
    tracker.init(frames[0], box)
    tracker.update(frames[1])
    compile_s = time.perf_counter() - t
    jx, cv, jx_cpu, cv_cpu, loads = [], [], [], [], []
    first_jx, _ = jaxsal_pass(tracker, frames, box)  # warm-up (compiled already: page faults, thread pools)
    first_cv, _ = csrt_pass(frames, box)
    for _ in range(passes):
        w, c = jaxsal_pass(tracker, frames, box)
        jx += w
        jx_cpu += c
        w, c = csrt_pass(frames, box)
        cv += w
        cv_cpu += c
        loads.append(round(os.getloadavg()[0], 2))
    res = {"environment": env, "sequence": "DragonBaby", "frame_size": f"{frames.shape[2]}x{frames.shape[1]}",
           "frames_per_pass": int(frames.shape[0]), "timed_passes": passes, "mode": args.mode, "n_particles": N,
           "compile_seconds_first_init_and_update": round(compile_s, 2),
           "warmup_pass_p50_ms": {"jaxsal": percentiles(first_jx)["p50"], "csrt": percentiles(first_cv)["p50"]},
           "jaxsal_update_ms": percentiles(jx), "csrt_update_ms": percentiles(cv),
           "jaxsal_update_cpu_ms": percentiles(jx_cpu), "csrt_update_cpu_ms": percentiles(cv_cpu),
           "loadavg_1min_per_pass": loads}
    res["ratio_csrt_over_jaxsal_p50"] = round(res["csrt_update_ms"]["p50"] / res["jaxsal_update_ms"]["p50"], 2)
    res["breakdown_ms"] = breakdown(frames, box, args.mode, max(1, passes // 2))
    b = res["breakdown_ms"]
    res["host_overhead_p50_ms"] = b["host_overhead"]["p50"]
    res["targets"] = {"p50_ms": TARGET_P50_MS, "p99_ms": TARGET_P99_MS,
                      "p50_met": res["jaxsal_update_ms"]["p50"] <= TARGET_P50_MS,
                      "p99_met": res["jaxsal_update_ms"]["p99"] <= TARGET_P99_MS}
    res["environment"]["loadavg_end"] = [round(x, 2) for x in os.getloadavg()]
    out = Path("/tmp") if args.quick else HERE / "results"
    out.mkdir(parents=True, exist_ok=True)
    stem = ("bench_latency" if args.mode == "full" else f"bench_latency.{args.mode}") + (".xla_default" if args.xla_default else "")
    (out / f"{stem}.json").write_text(json.dumps(res, indent=1) + "\n")
    (out / f"{stem}.md").write_text(markdown(res))
    print(markdown(res))


def markdown(r: dict) -> str:
    e = r["environment"]
    j, c, b = r["jaxsal_update_ms"], r["csrt_update_ms"], r["breakdown_ms"]
    bc = b["cpu"]
    row = lambda name, s: f"| {name} | {s['p50']:.2f} | {s['p90']:.2f} | {s['p99']:.2f} | {s['max']:.2f} | {s['n']} |"
    row2 = lambda name, s, t: (f"| {name} | {s['p50']:.2f} | {s['p90']:.2f} | {s['p99']:.2f} | {s['max']:.2f} | "
                               f"{t['p50']:.2f} | {t['p99']:.2f} | {s['n']} |")
    lines = [
        "# jaxsal.Tracker.update latency vs OpenCV CSRT (issue 17)", "",
        f"`{e['command']}` — {e['date']}, {e['machine']}; "
        f"Python {e['python']}, JAX {e['jax']} ({e['jaxlib_backend']}), NumPy {e['numpy']}, OpenCV {e['opencv']}, "
        f"jaxsal {e['jaxsal']} ({e['source']}); process niceness {e['nice']}.", "",
        f"Load average (1, 5, 15 min) at start {e['loadavg_start']}, at end {e['loadavg_end']}, "
        f"1-min load after each timed pass {r['loadavg_1min_per_pass']} on {e['cpus']} cores shared with other "
        "experiments: the wall times (what a caller waits) include waiting for a core, so they are the machine's "
        "as much as the tracker's; the CPU times (process time of all threads per call) are what a call costs.", "",
        f"{r['sequence']} {r['frame_size']}, {r['frames_per_pass']} frames a pass, mode `{r['mode']}`, "
        f"N = {r['n_particles']}; {r['timed_passes']} timed passes after a warm-up pass, jaxsal and CSRT alternating "
        "pass by pass in one process; frames decoded to BGR before timing.", "",
        ("XLA flags: `XLA_FLAGS=" + e.get("xla_flags", "") + "` (`jaxsal.xla_flags.apply()`, and "
         "`unroll_threefry()` since 2026-12-21 15:00, as the `jaxsal` command "
         "does: XLA:CPU runs the step's small loops as one kernel each; bench_latency.xla_default.md is the same run at "
         "JAX's defaults, `--xla-default`)." if "xla_backend_extra_options" in e.get("xla_flags", "") else
         "XLA flags: JAX's defaults (`--xla-default`; bench_latency.md runs with `jaxsal.xla_flags.apply()`)."), "",
        f"Compile (first `init` + `update` on a new frame size): {r['compile_seconds_first_init_and_update']:.1f} s.", "",
        "| per frame, ms | wall p50 | wall p90 | wall p99 | wall max | CPU p50 | CPU p99 | frames |",
        "|---|---|---|---|---|---|---|---|",
        row2("`jaxsal.Tracker.update`", j, r["jaxsal_update_cpu_ms"]),
        row2("OpenCV CSRT `update()`", c, r["csrt_update_cpu_ms"]), "",
        f"CSRT / jaxsal at wall p50: {r['ratio_csrt_over_jaxsal_p50']}x. Targets p50 <= {r['targets']['p50_ms']} ms: "
        f"{'met' if r['targets']['p50_met'] else 'not met'}; p99 <= {r['targets']['p99_ms']} ms: "
        f"{'met' if r['targets']['p99_met'] else 'not met'}.", "",
        "## Where the time goes (synchronised per frame, all parts on the same frame)", "",
        "| part, ms | wall p50 | wall p90 | wall p99 | wall max | CPU p50 | CPU p99 | frames |",
        "|---|---|---|---|---|---|---|---|",
        row2("`Tracker.update`", b["update"], bc["update"]),
        row2("its two programs called directly (features, then step; one wait)", b["programs"], bc["programs"]),
        row2("host overhead: `update` minus the programs, per frame", b["host_overhead"], bc["host_overhead"]),
        row2("frame to device (`device_put`)", b["to_device"], bc["to_device"]),
        row2("features (HSI bins, PFT saliency, gradients) alone", b["features"], bc["features"]),
        row2("particle step on those features alone", b["particle_step"], bc["particle_step"]),
        row2("features + step fused in one jitted program (the earlier `Tracker`)", b["fused_one_program"],
             bc["fused_one_program"]),
        row2("checked wrapper `jaxsal.step` (baseline)", b["jaxsal_step_wrapper"], bc["jaxsal_step_wrapper"]), "",
        f"Host overhead of `update` beyond its compiled programs (median of the per-frame difference): "
        f"{r['host_overhead_p50_ms']:.2f} ms wall, {bc['host_overhead']['p50']:.2f} ms CPU.", "",
    ]
    del row
    return "\n".join(lines)


if __name__ == "__main__":
    main()
