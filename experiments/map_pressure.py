"""Memory mappings of a process that tracks many frame sizes, with and without jaxsal.program_memory.

XLA:CPU's programs are loaded by LLVM's JIT, which maps each program's
sections apart; JAX keeps every compiled program, and Linux allows a process
``vm.max_map_count`` mappings (65,530 by default). This tracks a short
generated clip at ``--sizes`` frame sizes (each compiles ``full``'s features
program, and init and step where its canvas is new), one after another in one
process, and records ``/proc/self/maps`` after each; with ``--fraction F``
(``program_memory.FRACTION``, 0.5 in the library) the drops happen at
``F x vm.max_map_count``, so a small ``F`` shows in a few minutes what the
default does after ~35 canvases. ``--off`` disables the drops (what the
library did before).

    /work/main/.venv/bin/python experiments/map_pressure.py [--sizes 8] [--fraction 0.1] [--off] [--mode full]

Writes experiments/results/map_pressure[.off].{md,json}.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import time
from pathlib import Path

import _machine  # experiments/_machine.py: the CPU and its ISA
import jax
import numpy as np

from jaxsal import presets, program_memory, synthetic, tracker

OUT = Path(__file__).resolve().parent / "results"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, default=8)
    ap.add_argument("--fraction", type=float, default=0.1)
    ap.add_argument("--off", action="store_true", help="never drop programs")
    ap.add_argument("--mode", default="full")
    a = ap.parse_args(argv)
    program_memory.FRACTION = 1.0 if a.off else a.fraction  # 1: never drop (the library before program_memory)
    cfg, prm = presets.preset(a.mode)
    limit = program_memory.map_limit()
    rows, t0, load0 = [], time.time(), os.getloadavg()
    start = program_memory.map_count()
    for i in range(a.sizes):
        h, w = 240 + 40 * i, 320 + 56 * i
        clip = synthetic.synthetic_clip(n_frames=4, height=h, width=w)
        t = time.perf_counter()
        _, info = tracker.track(jax.random.key(0), cfg, prm, clip.frames, clip.boxes[0])
        box = np.asarray(info.box)
        rows.append(dict(size=f"{w}x{h}", maps=program_memory.map_count(), releases=program_memory.releases(),
                         seconds=time.perf_counter() - t, last_box=box[-1].tolist()))
        print(json.dumps(rows[-1]), flush=True)
    res = dict(date=datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"), git=_machine.source(),
               cpu=_machine.cpu(), python=platform.python_version(), jax=jax.__version__, mode=a.mode,
               fraction=a.fraction, off=a.off, limit=limit, start_maps=start, rows=rows, seconds=time.time() - t0,
               load_start=load0, load_end=os.getloadavg())
    name = "map_pressure" + (".off" if a.off else "")
    (OUT / f"{name}.json").write_text(json.dumps(res, indent=1))
    lines = [f"# Memory mappings while tracking {a.sizes} frame sizes in one process ({'drops off' if a.off else f'program_memory, FRACTION = {a.fraction}'})",
             "", f"Reproduce: `/work/main/.venv/bin/python experiments/map_pressure.py --sizes {a.sizes} --fraction {a.fraction}"
             + (" --off" if a.off else "") + f" --mode {a.mode}`", "",
             f"{res['date']}, {res['cpu']}, 2 cores; source {res['git']}, Python {res['python']}, JAX {res['jax']}; "
             f"`vm.max_map_count` {limit}" + ("" if a.off else f" (the first drop above {int(a.fraction * limit)}; after it, above the floor plus "
                                    f"{a.fraction} of the room left)")
             + f"; {res['seconds']:.0f} s; {start} mappings after import.", "",
             f"`jaxsal.track` of preset `{a.mode}` on a 4-frame generated clip at each size (a new size: its features "
             "program compiled, and init and step where its canvas is new; 600x440 shares 544x400's), one after another.", "",
             "| size | mappings after | drops so far | s |", "|---|---|---|---|"]
    lines += [f"| {r['size']} | {r['maps']} | {r['releases']} | {r['seconds']:.1f} |" for r in rows]
    (OUT / f"{name}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    sys.exit(main())
