"""The first result of ``jaxsal track`` on a new frame size (issue 15's compile target), command by command.

Each row is one fresh ``jaxsal track`` process on a short image folder cut from a real
sequence (the first ``--frames`` frames; ``full``, N = 256; ``--out`` written), timed from
the start of the process to its exit, so the time covers Python and JAX's import, reading
the frames, tracing, compiling or loading the programs, and tracking the clip: an upper
bound on its first result. The rows run in order against one persistent compilation cache
(``$JAXSAL_JAX_CACHE``, a fresh folder), as a user's runs do:

1. 640x360 (DragonBaby) on an empty cache: everything compiles.
2. 624x352 (DragonBaby, cropped): a frame size never seen, on the same canvas
   (``jaxsal.kernel.canvas``): its features programs compile, init and the step load.
3. 640x360 again: the same size, every program from the cache that the cache keeps.
4. 320x240 (Couple): a size on a new canvas: everything compiles.
5. 312x248 (Couple, cropped and padded by edge replication): a new size on 320x240's canvas.
6. 624x352 again, without the persistent cache (``JAXSAL_JAX_CACHE_MAX=0``):
   what a new size costs when nothing is kept between processes.
7. ``jaxsal.Tracker`` (init, then update frame by frame) on 640x360: its own init and step programs.
8. ``jaxsal.Tracker`` on 624x352: a new size on the same canvas (what a VOT run's next process sees).

The command's own ``compile`` figure (what its runner timed as compile) is given beside
the wall time. Before the canvases every new frame size compiled every program; the same
rows on an older checkout (``git worktree add /tmp/before 38a7e28``) show it:

    .venv/bin/python experiments/compile_new_size.py [--frames 40]
    .venv/bin/python experiments/compile_new_size.py --source /tmp/before --name before

Writes experiments/results/compile_new_size[.NAME].{md,json}.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _machine  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
OTB = ROOT.parent / "shared" / "data" / "otb"
OUT = ROOT / "experiments" / "results"


def _clip(name: str, n: int, dst: Path, shape=None) -> str:
    """The first ``n`` frames of sequence ``name`` as PNGs in ``dst`` (cropped or edge-padded to
    ``shape`` = (H, W)); returns the ground truth's first box as ``x,y,w,h``."""
    from jaxsal import datasets

    seq = datasets.load_sequence(str(OTB / name))
    dst.mkdir(parents=True)
    for i, p in enumerate(seq.frame_paths[:n]):
        img = cv2.imread(str(p))
        if shape is not None:
            h, w = shape
            img = img[:h, :w]
            img = np.pad(img, ((0, h - img.shape[0]), (0, w - img.shape[1]), (0, 0)), mode="edge")
        cv2.imwrite(str(dst / f"{i + 1:04d}.png"), img)
    return ",".join(f"{v:g}" for v in seq.init_box)


def _run(cmd: list[str], env: dict) -> dict:
    """One fresh process, timed from its start to its exit, and its own ``(compile Xs)`` figure."""
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{p.stdout}\n{p.stderr}")
    m = re.search(r"\(compile ([0-9.]+)s\)", p.stdout)
    return {"wall_s": round(wall, 2), "compile_s": float(m.group(1)) if m else None, "stdout": p.stdout.strip()}


def _track_cmd(folder: Path, box: str, out: Path) -> list[str]:
    return [sys.executable, "-m", "jaxsal.cli", "track", str(folder), "--init", box, "--out", str(out)]


_TRACKER = """
import sys, time
t0 = time.perf_counter()
from pathlib import Path
import cv2
from jaxsal import Tracker
from jaxsal.cli.common import enable_compile_cache
enable_compile_cache()  # as the jaxsal command (trax) does
frames = sorted(Path(sys.argv[1]).glob("*.png"))
x, y, w, h = (float(v) for v in sys.argv[2].split(","))
t = Tracker("full", n_particles=256)
t.init(cv2.imread(str(frames[0])), (x - 1, y - 1, w, h))
t.update(cv2.imread(str(frames[1])))
first = time.perf_counter() - t0
for f in frames[2:]:
    t.update(cv2.imread(str(f)))
print(f"(compile {first:.2f}s)")
"""


def _tracker_cmd(folder: Path, box: str) -> list[str]:
    """A process that runs ``jaxsal.Tracker`` (init, then update frame by frame) over the folder; its
    ``compile`` figure is the time from the process's start to the first update's result."""
    return [sys.executable, "-c", _TRACKER, str(folder), box]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--source", help="a checkout whose src/ the jaxsal processes import instead (e.g. an older commit, "
                                     "for the same rows before a change); the results go to compile_new_size.<NAME>.*")
    ap.add_argument("--name", help="suffix of the result files (default: none)")
    ap.add_argument("--no-exported", action="store_true",
                    help="without the store of exported programs ($JAXSAL_EXPORTED=0; jaxsal.exported)")
    args = ap.parse_args()
    import jax

    info = {"cpu": _machine.cpu(), "cores": os.cpu_count(), "python": platform.python_version(), "jax": jax.__version__,
            "commit": _machine.source(), "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "load": round(os.getloadavg()[0], 2)}
    tmp = Path(tempfile.mkdtemp(prefix="jaxsal-compile-"))
    try:
        clips = {
            "640x360": _clip("DragonBaby", args.frames, tmp / "a"),
            "624x352": _clip("DragonBaby", args.frames, tmp / "b", (352, 624)),
            "320x240": _clip("Couple", args.frames, tmp / "c"),
            "312x248": _clip("Couple", args.frames, tmp / "d", (248, 312)),
        }
        folder = {"640x360": tmp / "a", "624x352": tmp / "b", "320x240": tmp / "c", "312x248": tmp / "d"}
        env = dict(os.environ, JAXSAL_JAX_CACHE=str(tmp / "xla"), JAXSAL_CACHE=str(tmp / "cache"))
        if args.source:
            env["PYTHONPATH"] = str(Path(args.source).resolve() / "src")
        if args.no_exported:
            env["JAXSAL_EXPORTED"] = "0"
        plan = [("640x360", "empty cache", env), ("624x352", "new size, same canvas", env),
                ("640x360", "same size again", env), ("320x240", "new canvas", env),
                ("312x248", "new size, 320x240's canvas", env),
                ("624x352", "new size, no persistent cache", dict(env, JAXSAL_JAX_CACHE_MAX="0",
                                                                  JAXSAL_JAX_CACHE=str(tmp / "none"))),
                ("640x360", "Tracker: its programs (not track's)", env),
                ("624x352", "Tracker: new size, same canvas", env)]
        t0 = time.perf_counter()
        imp = subprocess.run([sys.executable, "-c", "import time; t = time.perf_counter(); import jaxsal, jax; "
                              "jax.numpy.zeros(1).block_until_ready(); print(time.perf_counter() - t); "
                              "print(jaxsal.__file__)"], capture_output=True, text=True, check=True, env=env)
        imported = imp.stdout.split()
        rows = []
        for i, (size, what, e) in enumerate(plan):
            cmd = (_tracker_cmd(folder[size], clips[size]) if what.startswith("Tracker")
                   else _track_cmd(folder[size], clips[size], tmp / f"boxes{i}.txt"))
            r = _run(cmd, e)
            rows.append({"size": size, "what": what, **r})
            print(f"{size:8s} {what:32s} {r['wall_s']:6.2f} s (compile {r['compile_s']} s)", flush=True)
        total = time.perf_counter() - t0
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if args.source:
        info["commit"] = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=args.source, capture_output=True,
                                        text=True).stdout.strip() + " (--source)"
    res = {"machine": info, "frames": args.frames, "import_s": round(float(imported[0]), 2), "jaxsal": imported[1],
           "rows": rows, "seconds": round(total, 1)}
    stem = "compile_new_size" + (f".{args.name}" if args.name else "")
    (OUT / f"{stem}.json").write_text(json.dumps(res, indent=2) + "\n")
    lines = [
        "# The first result of `jaxsal track` on a new frame size (issue 15)",
        "",
        f"`python experiments/compile_new_size.py {' '.join(sys.argv[1:])}` on {info['cpu']}, {info['cores']} CPUs, "
        f"Python {info['python']}, jax {info['jax']}, source {info['commit']}, {info['date']}; load average "
        f"{info['load']} at the start; {total:.0f} s in all.",
        "",
        f"Each row is one fresh `jaxsal track FOLDER --init BOX --out F` process (`full`, N = 256) on the first "
        f"{args.frames} frames of a real sequence, in this order, against one persistent compilation cache; wall "
        f"time from the process's start to its exit (import, frame reading, tracing, compiling or loading, "
        f"tracking: an upper bound on the first result). Import of jaxsal and JAX alone: {res['import_s']} s.",
        "",
        "Rows 7-8 are `jaxsal.Tracker` (the frame-by-frame API that `jaxsal trax` serves to the VOT toolkit, "
        "which starts a process per sequence) in a fresh process with the caches the command sets up: its "
        "compile column is the time from the process's start to the first `update`'s result.",
        "",
        "| # | frames | run | wall s | of it compile s (the command's figure) |",
        "|---|---|---|---|---|",
    ]
    for i, r in enumerate(rows, 1):
        lines.append(f"| {i} | {r['size']} | {r['what']} | {r['wall_s']:.2f} | {r['compile_s']} |")
    if args.source:
        lines += ["", f"jaxsal imported from `{args.source}/src` (the checkout named above), not this tree: the "
                  "rows read as that code behaves (before the canvases every new frame size compiles every "
                  "program; only row 3, a size seen before, loads them)."]
    else:
        lines += ["", "A new frame size on a canvas the cache holds (rows 2 and 5) compiles only its features "
                  "programs; the init and step programs, most of the compile, come from the cache. A new canvas "
                  "(rows 1 and 4) or no persistent cache (row 6) compiles everything, as every new frame size did "
                  "before the canvases (compile_new_size.before.md)."]
    (OUT / f"{stem}.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {OUT / stem}.md (jaxsal from {imported[1]})")


if __name__ == "__main__":
    main()
