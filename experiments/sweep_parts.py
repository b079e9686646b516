"""What a configuration-frame of a sweep costs, part by part (issue 15's ">= 1,000 at P = 64").

The sweep benchmark (bench_sweep.py) shows that a batch of settings shares the
frame features but pays every setting's step in full. This measures which
part of that step costs what *inside a batch*: ``jaxsal.sweep.sweep_sequence``
on Couple (320x240, the first 65 frames), ``full`` at N = 256, the same P
random settings as bench_sweep (``_configs``), one device, with one part of
``full`` switched off or made smaller per variant:

* ``ring=0`` (the ring histogram of every box), ``svm_budget=0`` (the ASVM),
  ``cf_size=0`` (the correlation template), ``redetect_candidates=0``,
  ``surround=0`` (the background model);
* ``saliency_grid=4`` (12 -> 4 saliency samples a side) and ``grid=12``
  (24 -> 12 colour and ring samples a side): the histogram samples' cost.

Every variant is compiled first; then each of ``--rounds`` rounds runs every
variant once, in a rotating order, in this one process, so the vm's drift
hits all alike. A part's cost is the paired difference, per round, of
``full``'s time and the variant's, median over rounds, per configuration-frame.

    .venv/bin/python experiments/sweep_parts.py [--p 32] [--rounds 5]

Writes experiments/results/sweep_parts.{md,json}.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import platform
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
OUT = HERE / "results" / "sweep_parts"
VARIANTS = {
    "full": {},
    "ring=0": dict(ring=0.0),
    "svm_budget=0": dict(svm_budget=0),
    "cf_size=0": dict(cf_size=0),
    "redetect_candidates=0": dict(redetect_candidates=0),
    "surround=0": dict(surround=0.0),
    "saliency_grid=4": dict(saliency_grid=4),
    "grid=12": dict(grid=12),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--p", type=int, default=32, help="settings in the batch (default 32)")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--frames", type=int, default=65)
    args = ap.parse_args()

    from jaxsal import xla_flags

    xla_flags.apply()  # as the jaxsal command (one device: the variants share this process's cores)
    xla_flags.unroll_threefry()
    import _machine
    import jax
    import numpy as np
    from bench_sweep import DATA, _configs

    from jaxsal import datasets, presets, sweep

    t_start = time.perf_counter()
    load_start = round(os.getloadavg()[0], 2)
    seq = next(s for s in datasets.list_sequences(DATA) if s.name == "Couple")
    frames = np.asarray(datasets.load_frames(seq)[: args.frames])
    config, base = presets.preset("full", n_particles=256)
    params = sweep.stack_params(_configs(args.p), base)
    key = jax.random.key(0)
    n_cf = args.p * (frames.shape[0] - 1)
    progs, compile_s = {}, {}
    for name, over in VARIANTS.items():
        cfg = dataclasses.replace(config, **over)
        progs[name] = (cfg, sweep.Programs())
        sweep.sweep_sequence(key, cfg, params, frames, seq.init_box, block=args.p, programs=progs[name][1])
        compile_s[name] = progs[name][1].stats.compile_seconds
    times = {n: [] for n in VARIANTS}
    names = list(VARIANTS)
    for r in range(args.rounds):
        for name in names[r % len(names):] + names[: r % len(names)]:
            cfg, pr = progs[name]
            t = time.perf_counter()
            sweep.sweep_sequence(key, cfg, params, frames, seq.init_box, block=args.p, programs=pr)
            times[name].append(time.perf_counter() - t)
    full = np.asarray(times["full"])
    rows = {}
    for name in names:
        a = np.asarray(times[name])
        rows[name] = {"ms_per_cfg_frame": 1e3 * float(np.median(a)) / n_cf,
                      "saving_ms_per_cfg_frame": 1e3 * float(np.median(full - a)) / n_cf,
                      "cfg_frames_per_s": n_cf / float(np.median(a)), "compile_s": compile_s[name],
                      "round_s": [float(x) for x in a]}
    head = _machine.source()
    res = {"command": "python experiments/sweep_parts.py " + " ".join(sys.argv[1:]), "p": args.p, "rounds": args.rounds,
           "frames": int(frames.shape[0]), "machine": f"{_machine.cpu()}, {os.cpu_count()} CPUs",
           "python": platform.python_version(), "jax": jax.__version__, "git": head,
           "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"), "load_start": load_start,
           "load_end": round(os.getloadavg()[0], 2), "seconds": time.perf_counter() - t_start,
           "xla_flags": os.environ.get("XLA_FLAGS", ""), "variants": rows}
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.with_suffix(".json").write_text(json.dumps(res, indent=1))
    L = ["# A sweep's configuration-frame, part by part (issue 15)\n",
         f"`{res['command'].strip()}` on {res['machine']}, Python {res['python']}, jax {res['jax']}, source {head}, "
         f"{res['date']}; load average {load_start} at the start, {res['load_end']} at the end; {res['seconds']:.0f} s in "
         f"all; `XLA_FLAGS={res['xla_flags']}`, one device.\n",
         f"Couple 320x240, {res['frames']} frames, `full`, N = 256, P = {args.p} settings in one block "
         f"(bench_sweep.py's random settings), {args.rounds} rounds, every variant once a round in a rotating order. "
         "*Saving* is the paired per-round difference of `full`'s time and the variant's, median over the rounds "
         "(negative: the variant is slower).\n",
         "| variant | ms per configuration-frame | saving vs full, ms | configuration-frames/s | compile s |",
         "|---|---|---|---|---|"]
    for name, r in rows.items():
        L.append(f"| {name} | {r['ms_per_cfg_frame']:.3f} | {r['saving_ms_per_cfg_frame']:+.3f} | "
                 f"{r['cfg_frames_per_s']:.0f} | {r['compile_s']:.1f} |")
    OUT.with_suffix(".md").write_text("\n".join(L) + "\n")
    print("\n".join(L))


if __name__ == "__main__":
    sys.path.insert(0, str(HERE))
    main()
