"""Where the compile of a new frame size goes (issue 15's "first result <= 5 s").

``jaxsal track`` on a frame size it has not seen compiles three programs
(``jaxsal.tracker``'s private ``_first_features``, ``_init_state``,
``_chunk_features`` and ``_chunk_scan``: frame 0's features; the models and the
cloud; a chunk's features; the particle step under ``lax.scan``; since the
canvases the second and fourth are compiled per canvas, not per frame size,
which experiments/compile_new_size.py measures, and one target's ``track``
takes frame 0's features from the chunks' program instead of the first). Each child process below starts fresh,
with JAX's persistent compilation cache off, on DragonBaby's 640x360 frames,
``full`` at N = 256 and the small-loop XLA flag the ``jaxsal`` command sets,
and measures:

* ``programs``: per program, tracing, lowering to StableHLO (and its size in
  lines) and the XLA compile, one after another; the process's CPU time over
  the compiles against their wall time (XLA:CPU compiles the fusions of one
  program on a pool of codegen threads); and, from a ``jax.profiler`` trace of
  each compile, XLA's phases: HLO passes, thunk emission (the fusion
  emitters), kernel consumption, LLVM code generation, and the number of
  fusions it compiled.
* ``threads``: the same three compiles started together in three Python
  threads (what overlapping them could save on these cores).
* ``variants``: the init and scan compiles of ``full`` with one part off
  (the ASVM, the correlation template, re-detection, the surround model) and
  of ``fused`` (all four off): which part costs how much compile.
* ``flags``: the scan's compile and its run time per frame with an extra XLA
  flag, against none, each in its own process (compile cost is not worth
  trading for run time: the tracker runs a frame size for minutes).

    .venv/bin/python experiments/compile_profile.py [--quick]

Writes experiments/results/compile_profile.{md,json}.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import datetime
import glob
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
DATA = ROOT.parent / "shared" / "data" / "otb"
OUT = HERE / "results" / "compile_profile"
# = jaxsal.xla_flags.SMALL_LOOPS, spelled out: importing jaxsal here would import JAX before child_programs times it
SMALL_LOOPS = "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=65536"
VARIANTS = {
    "full": {},
    "no ASVM (svm_budget=0)": dict(svm_budget=0),
    "no template (cf_size=0)": dict(cf_size=0),
    "no re-detection (redetect_candidates=0)": dict(redetect_candidates=0),
    "no surround model (surround=0)": dict(surround=0.0),
    "fused (all four off)": dict(svm_budget=0, cf_size=0, redetect_candidates=0, surround=0.0),
}
FLAGS = ["", "--xla_backend_optimization_level=1", "--xla_llvm_disable_expensive_passes=true",
         "--xla_cpu_parallel_codegen_split_count=64", "--xla_cpu_use_fusion_emitters=false"]


# --------------------------------------------------------------------------- children


def _setup(n_frames: int = 34, config_overrides: dict | None = None, shapes: bool = True):
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxsal import datasets, presets, tracker
    from jaxsal.params import check_params

    seq = datasets.load_sequence(DATA / "DragonBaby")
    frames = np.asarray(datasets.load_frames(seq)[:n_frames])
    cfg, prm = presets.preset("full", n_particles=256)
    cfg = dataclasses.replace(cfg, **(config_overrides or {}))
    prm = check_params(prm)
    hw = tuple(frames.shape[1:3])
    key = jax.random.key(0)
    k0 = jax.random.fold_in(key, 0)
    box = jnp.asarray(seq.init_box, jnp.float32)
    f0, f1 = jnp.asarray(frames[0]), jnp.asarray(frames[1])
    chunk = jnp.asarray(frames[1:1 + cfg.chunk])
    valid = jnp.ones(cfg.chunk, bool)
    out = dict(frames=frames, cfg=cfg, prm=prm, hw=hw, key=key, k0=k0, box=box, f0=f0, f1=f1, chunk=chunk, valid=valid)
    out["args"] = {"first": lambda: (cfg, hw, None, prm, f0, f1),
                   "init": lambda feats0: (cfg, None, k0, prm, feats0, box),
                   "features": lambda state: (cfg, hw, None, prm, state.prev_intensity, chunk),
                   "scan": lambda state, feats: (cfg, None, key, jnp.uint32(1), prm, state, feats, valid)}
    if shapes:  # (tracing them here fills JAX's tracing cache: child_programs traces itself, to time it)
        feats0 = jax.eval_shape(lambda: tracker._first_features(cfg, hw, None, prm, f0, f1))
        state, _ = jax.eval_shape(lambda f: tracker._init_state(cfg, None, k0, prm, f, box), feats0)
        feats = jax.eval_shape(lambda s: tracker._chunk_features(cfg, hw, None, prm, s.prev_intensity, chunk), state)
        out["jobs"] = [("first", tracker._first_features, out["args"]["first"]()),
                       ("init", tracker._init_state, out["args"]["init"](feats0)),
                       ("features", tracker._chunk_features, out["args"]["features"](state)),
                       ("scan", tracker._chunk_scan, out["args"]["scan"](state, feats))]
    return out


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _phases(trace_dir: str) -> dict:
    """XLA's compile phases (ms, summed over threads where they run on several) from a profiler trace."""
    import jax

    files = glob.glob(os.path.join(trace_dir, "**", "*.xplane.pb"), recursive=True)
    agg = collections.defaultdict(float)
    count = collections.Counter()
    for plane in jax.profiler.ProfileData.from_file(files[-1]).planes:
        for line in plane.lines:
            for ev in line.events:
                agg[ev.name] += ev.duration_ns / 1e6
                count[ev.name] += 1
    hlo = sum(v for k, v in agg.items() if k.startswith("HLO passes"))
    return {"pjrt_compile_ms": agg.get("PjRtCpuClient::Compile", 0.0), "hlo_passes_ms": hlo,
            "run_backend_ms": agg.get("CpuCompiler::RunBackend", 0.0),
            "emit_thunks_ms": agg.get("ThunkEmitter::EmitEntryComputation", 0.0),
            "consume_kernels_ms": agg.get("ThunkEmitter::ConsumeKernels", 0.0),
            "llvm_codegen_ms": agg.get("JitCompiler::Compile", 0.0),
            "fusion_compile_thread_ms": agg.get("FusionCompiler::Compile", 0.0),
            "fusions": int(count.get("FusionCompiler::Compile", 0))}


def child_programs() -> dict:
    t0 = time.perf_counter()
    import jax

    from jaxsal import tracker

    import_s = time.perf_counter() - t0
    s = _setup(shapes=False)
    out = {"import_s": import_s, "programs": {}}
    wall = cpu = 0.0
    shapes: list = []  # each program's output shapes feed the next one's arguments
    for name, fn in (("first", tracker._first_features), ("init", tracker._init_state),
                     ("features", tracker._chunk_features), ("scan", tracker._chunk_scan)):
        args = s["args"][name](*shapes)
        t = time.perf_counter()
        traced = fn.trace(*args)
        t1 = time.perf_counter()
        shapes = ([traced.out_info] if name == "first" else [traced.out_info[0]] if name == "init"
                  else shapes + [traced.out_info])
        lowered = traced.lower()
        t2 = time.perf_counter()
        with tempfile.TemporaryDirectory() as td:
            c0 = _cpu()
            jax.profiler.start_trace(td)
            t3 = time.perf_counter()
            lowered.compile()
            t4 = time.perf_counter()
            jax.profiler.stop_trace()
            c1 = _cpu()
            phases = _phases(td)
        wall += t4 - t3
        cpu += c1 - c0
        out["programs"][name] = {"trace_s": t1 - t, "lower_s": t2 - t1, "compile_s": t4 - t3,
                                 "stablehlo_lines": lowered.as_text().count("\n"), **phases}
    out["compile_wall_s"], out["compile_cpu_s"] = wall, cpu
    return out


def child_threads() -> dict:
    s = _setup()
    times: dict = {}

    def comp(name, fn, args):
        t = time.perf_counter()
        fn.lower(*args).compile()
        times[name] = time.perf_counter() - t

    c0, t0 = _cpu(), time.perf_counter()
    threads = [threading.Thread(target=comp, args=job) for job in s["jobs"]]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    return {"total_s": time.perf_counter() - t0, "cpu_s": _cpu() - c0, "per_program_s": times}


def child_variants() -> dict:
    out = {}
    for label, over in VARIANTS.items():
        s = _setup(config_overrides=over)
        row = {}
        for name, fn, args in s["jobs"]:
            if name in ("first", "features"):
                continue
            lowered = fn.lower(*args)
            t = time.perf_counter()
            lowered.compile()
            row[name + "_compile_s"] = time.perf_counter() - t
            row[name + "_stablehlo_lines"] = lowered.as_text().count("\n")
        out[label] = row
    return out


def child_flag() -> dict:
    import jax
    import numpy as np

    s = _setup(n_frames=1 + 3 * 32)
    (_, first, fia), (_, init, ia), (_, feat, fa), (_, scan, sa) = s["jobs"]
    c0, ci, cf = first.lower(*fia).compile(), init.lower(*ia).compile(), feat.lower(*fa).compile()
    t = time.perf_counter()
    cs = scan.lower(*sa).compile()
    compile_s = time.perf_counter() - t
    state, _ = ci(ia[2], ia[3], c0(*fia[3:]), ia[5])
    times, boxes = [], []
    for r in range(3):
        st = state
        for i in range(3):
            ch = jax.numpy.asarray(s["frames"][1 + 32 * i:33 + 32 * i])
            t = time.perf_counter()
            f = cf(s["prm"], st.prev_intensity, ch)
            st, info = cs(s["key"], jax.numpy.uint32(1 + 32 * i), s["prm"], st, f, jax.numpy.ones(32, bool))
            jax.block_until_ready(info)
            times.append((time.perf_counter() - t) / 32)
            if r == 0:
                boxes.append(np.asarray(info.box).tolist())
    return {"scan_compile_s": compile_s, "ms_per_frame": 1e3 * float(np.median(times)), "boxes": boxes}


# --------------------------------------------------------------------------- parent


def _run_child(kind: str, xla_flags: str) -> dict:
    env = dict(os.environ, XLA_FLAGS=xla_flags, JAX_ENABLE_COMPILATION_CACHE="false", PYTHONWARNINGS="ignore")
    p = subprocess.run([sys.executable, __file__, "--child", kind], env=env, capture_output=True, text=True, cwd=ROOT)
    if p.returncode != 0:
        raise RuntimeError(f"child {kind} ({xla_flags}) failed:\n{p.stderr[-3000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def write_md(res: dict, path: Path) -> None:
    L = []
    a = L.append
    a("# Where a new frame size's compile goes (issue 15)\n")
    a(f"`{res['command']}` on {res['machine']}, Python {res['python']}, jax {res['jax']}, source {res['git']}, "
      f"{res['date']}; load average {res['load_start']} at the start, {res['load_end']} at the end; {res['seconds']:.0f} s "
      "in all. Every figure below comes from a fresh process, JAX's persistent compilation cache off, XLA flag "
      f"`{SMALL_LOOPS}` (as the `jaxsal` command sets it) unless a row says otherwise. DragonBaby 640x360, `full`, "
      "N = 256, chunk 32.\n")
    p = res["programs"]
    a(f"## The programs of `jaxsal track` (import of jaxsal and JAX: {p['import_s']:.2f} s)\n")
    a("| program | trace s | lower s | XLA compile s | StableHLO lines | HLO passes s | thunk emission s | kernels s "
      "| LLVM codegen s (all threads) | fusions |")
    a("|---|---|---|---|---|---|---|---|---|---|")
    tot = {"trace_s": 0.0, "lower_s": 0.0, "compile_s": 0.0}
    for name, r in p["programs"].items():
        for k in tot:
            tot[k] += r[k]
        a(f"| {name} | {r['trace_s']:.2f} | {r['lower_s']:.2f} | {r['compile_s']:.2f} | {r['stablehlo_lines']} | "
          f"{r['hlo_passes_ms'] / 1e3:.2f} | {r['emit_thunks_ms'] / 1e3:.2f} | {r['consume_kernels_ms'] / 1e3:.2f} | "
          f"{r['llvm_codegen_ms'] / 1e3:.2f} | {r['fusions']} |")
    a(f"| all | {tot['trace_s']:.2f} | {tot['lower_s']:.2f} | {tot['compile_s']:.2f} | | | | | | |\n")
    a(f"The XLA compiles took {p['compile_wall_s']:.2f} s of wall time and {p['compile_cpu_s']:.2f} s of CPU "
      f"({p['compile_cpu_s'] / p['compile_wall_s']:.2f} cores busy on average): XLA:CPU already compiles one "
      "program's fusions in parallel on its codegen threads.\n")
    t = res["threads"]
    serial = tot["compile_s"] + tot["lower_s"]
    a(f"Started together in threads, lowering and compiling them took **{t['total_s']:.2f} s** "
      f"({t['cpu_s']:.2f} s CPU) against {serial:.2f} s one after another in the run above (lowering included): "
      f"{serial / t['total_s']:.2f}x.\n")
    a("## Which part costs compile (init and scan; same process per row group, so later rows reuse JAX's tracing caches)\n")
    a("| variant | init compile s | init StableHLO lines | scan compile s | scan StableHLO lines |")
    a("|---|---|---|---|---|")
    for label, r in res["variants"].items():
        a(f"| {label} | {r['init_compile_s']:.2f} | {r['init_stablehlo_lines']} | {r['scan_compile_s']:.2f} | "
          f"{r['scan_stablehlo_lines']} |")
    a("")
    a("## XLA flags: the scan's compile against its run time (each in its own process)\n")
    a("| extra flag | scan compile s | ms per frame (features + scan, median of 9 chunks) | boxes as without it |")
    a("|---|---|---|---|")
    base = res["flags"][""]
    for flag, r in res["flags"].items():
        same = "—" if flag == "" else ("bit for bit" if r["boxes"] == base["boxes"] else "**differ**")
        a(f"| {flag or '(none)'} | {r['scan_compile_s']:.2f} | {r['ms_per_frame']:.2f} | {same} |")
    a("")
    a("## Reading\n")
    pr = p["programs"]
    big = pr["init"]["compile_s"] + pr["scan"]["compile_s"]
    v = res["variants"]
    full_v = v["full"]["init_compile_s"] + v["full"]["scan_compile_s"]
    fused_v = v["fused (all four off)"]["init_compile_s"] + v["fused (all four off)"]["scan_compile_s"]
    a(f"In this run the init and scan programs (compiled per canvas) were {100 * big / tot['compile_s']:.0f} % of the XLA compile time, and "
      f"the scan's own compile went to thunk emission and LLVM code generation of its {pr['scan']['fusions']} fusions "
      f"more than to HLO passes ({pr['scan']['hlo_passes_ms'] / 1e3:.2f} s). Without the four parts `full` adds to "
      f"`fused`, init and scan compiled in {fused_v:.1f} s against {full_v:.1f} s: compile time follows the size of "
      "the step (single measurements; the vm's speed moves each by ~20 %). Compiling the programs at once in "
      f"threads gave {serial / t['total_s']:.2f}x: the cores are already busy.")
    for flag, r in res["flags"].items():
        if flag:
            same = r["boxes"] == base["boxes"]
            a(f"- `{flag}`: scan compile {r['scan_compile_s'] / base['scan_compile_s']:.2f}x, time per frame "
              f"{r['ms_per_frame'] / base['ms_per_frame']:.2f}x, boxes {'the same' if same else 'changed'}.")
    a("\nSo a shorter first result on a new frame size has to come from smaller programs (fewer distinct fusions in "
      "the step), or from not compiling per frame size, not from a different schedule of the same compiles.\n")
    path.write_text("\n".join(L))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--child", choices=["programs", "threads", "variants", "flag"])
    ap.add_argument("--quick", action="store_true", help="skip the flags table")
    args = ap.parse_args()
    if args.child:
        fn = {"programs": child_programs, "threads": child_threads, "variants": child_variants, "flag": child_flag}
        print(json.dumps(fn[args.child]()))
        return
    import jax

    sys.path.insert(0, str(HERE))
    import _machine

    t0 = time.perf_counter()
    res = {"command": "python experiments/compile_profile.py" + (" --quick" if args.quick else ""),
           "machine": f"{_machine.cpu()}, {os.cpu_count()} CPUs", "python": platform.python_version(),
           "jax": jax.__version__, "git": _machine.source(), "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
           "load_start": round(os.getloadavg()[0], 2)}
    res["programs"] = _run_child("programs", SMALL_LOOPS)
    res["threads"] = _run_child("threads", SMALL_LOOPS)
    res["variants"] = _run_child("variants", SMALL_LOOPS)
    res["flags"] = {} if args.quick else {f: _run_child("flag", f"{SMALL_LOOPS} {f}".strip()) for f in FLAGS}
    if args.quick:
        res["flags"][""] = _run_child("flag", SMALL_LOOPS)
    res["load_end"] = round(os.getloadavg()[0], 2)
    res["seconds"] = time.perf_counter() - t0
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.with_suffix(".json").write_text(json.dumps(res, indent=1))
    write_md(res, OUT.with_suffix(".md"))
    print(OUT.with_suffix(".md").read_text())


if __name__ == "__main__":
    main()
