"""Benchmark of the frame stream and the frame cache (GitHub issue 14, the I/O half).

Measures, one function each:

* :func:`bench_decode`: decode throughput of real sequences (a 1280x720 and a
  640x360 one from ``/work/shared/data/otb``) from JPEG through
  :func:`jaxsal.frames.iter_chunks` (the default pool and one worker), and
  reading the same frames back from the frame cache, in frames/s (median of
  ``--repeats`` after a warm-up, files in the page cache);
* :func:`sweep_verdict`: that decode cost per frame against a sweep's cost per
  frame at P = 64 (``experiments/results/bench_sweep.json``): does a sweep
  need the cache at all?
* :func:`bench_video_count`: what :func:`jaxsal.datasets.video_file` spends
  counting frames (``count_frames=True``) vs trusting the container's count;
* :func:`bench_stream_rss`: peak RSS (``VmHWM``, a fresh process per
  measurement) and wall time of reading a generated 1280x720 mp4v video of
  1,500 and 15,000 frames (:func:`make_video`, kept in ``--video-dir``, never
  in the repository) through ``iter_chunks``, with a consumer that does no work
  (decode-bound) and one that sleeps like a tracker at ``--consumer-fps``
  (compute-bound: the queue stays full, the worst case for memory); and, for
  contrast, :func:`jaxsal.datasets.load_frames` of the 1,500 frames into memory.

    /work/main/.venv/bin/python experiments/bench_stream.py [--quick]

Writes experiments/results/bench_stream.{md,json} (``--quick``: 150 / 1,500
frames, one repeat, written to /tmp/bench_stream.{md,json}).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import _machine  # experiments/_machine.py: the CPU and its ISA

HERE = Path(__file__).resolve().parent
DATA = HERE.parent.parent / "shared" / "data" / "otb"
SEQUENCES = ("uav123_10fps_wakeboard3", "DragonBaby")  # 1280x720 (275 frames), 640x360 (113 frames)
CHUNK = 32


def environment() -> dict:
    import cv2
    import numpy as np

    cpu = _machine.cpu()
    try:
        source = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=HERE, capture_output=True,
                                text=True, check=False).stdout.strip()
    except OSError:
        source = "unknown"
    return {"date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "machine": f"{cpu}, {os.cpu_count()} CPUs ({platform.platform()})",
            "python": platform.python_version(), "numpy": np.__version__, "opencv": cv2.__version__,
            "loadavg_start": [round(x, 2) for x in os.getloadavg()], "source": source}


def _fps(fn, frames: int, repeats: int) -> tuple[float, list[float]]:
    fn()  # warm-up: page cache, thread pool, OpenCV
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return frames / statistics.median(times), [round(frames / s, 1) for s in times]


def bench_decode(seq_dir: Path, repeats: int) -> dict:
    """Frames/s decoding JPEG through ``iter_chunks`` vs reading the frame cache."""
    from jaxsal import datasets, frames

    seq = datasets.load_sequence(seq_dir)

    def drain(**kw):
        n = 0
        for c in frames.iter_chunks(seq, CHUNK, **kw):
            n += len(c)
        assert n == seq.num_frames

    first = frames.decode_image(seq.frame_paths[0])
    out = {"sequence": seq.name, "frames": seq.num_frames, "size": f"{first.shape[1]}x{first.shape[0]}",
           "jpeg_mib": round(sum(p.stat().st_size for p in seq.frame_paths) / 2**20, 1),
           "workers": frames.default_workers()}
    for key, kw in (("jpeg", {}), ("jpeg_1worker", {"workers": 1}), ("jpeg_2workers", {"workers": 2})):
        out[f"{key}_fps"], out[f"{key}_fps_all"] = _fps(lambda kw=kw: drain(**kw), seq.num_frames, repeats)
    with tempfile.TemporaryDirectory(prefix="bench-stream-cache-") as root:
        drain(cache=root)  # writes the entry
        (entry,) = frames.cache_info(root)
        out["cache_mib"] = round(entry.bytes / 2**20, 1)
        out["cache_fps"], out["cache_fps_all"] = _fps(lambda: drain(cache=root), seq.num_frames, repeats)
    for k in [k for k in out if k.endswith("_fps")]:
        out[k] = round(out[k], 1)
    out["decode_ms_per_frame"] = round(1000 / out["jpeg_fps"], 2)
    return out


def sweep_verdict(decode: list[dict], p: int = 64) -> dict:
    """Decode time per frame as a share of a ``p``-configuration sweep's time per frame."""
    path = HERE / "results" / "bench_sweep.json"
    if not path.is_file():
        return {"note": f"{path} not found: no sweep cost to compare with"}
    rows = {r["p"]: r for r in json.loads(path.read_text())["p_rows"]}
    if p not in rows:
        return {"note": f"no P = {p} row in {path}"}
    sweep_ms = 1000 * p / rows[p]["batched_cfps"]  # one sequence frame, all p configurations
    verdict = {"p": p, "sweep_ms_per_frame": round(sweep_ms, 1),
               "sweep_source": f"{path.relative_to(HERE.parent)} (P = {p}, {rows[p]['frame_size']}, "
                               f"{rows[p]['batched_cfps']:.0f} cfg-frames/s)", "rows": []}
    for d in decode:
        share = d["decode_ms_per_frame"] / (d["decode_ms_per_frame"] + sweep_ms)
        verdict["rows"].append({"size": d["size"], "decode_ms_per_frame": d["decode_ms_per_frame"],
                                "share_unhidden": round(share, 4),
                                "cache_would_save_ms_per_frame": round(d["decode_ms_per_frame"]
                                                                       - 1000 / d["cache_fps"], 2),
                                "share_pct": f"{share:.1%}", "cache_pays": share > 0.10})
    verdict["threshold"] = 0.10  # decode adding more than this to a sweep would make the cache worth it
    verdict["needs_cache"] = any(r["cache_pays"] for r in verdict["rows"])
    return verdict


def make_video(path: Path, n: int, width: int = 1280, height: int = 720, fps: float = 30.0) -> Path:
    """A cheap synthetic mp4v video (moving rectangles on a checkerboard); reused when it exists."""
    import cv2
    import numpy as np

    if path.is_file():
        cap = cv2.VideoCapture(str(path))
        count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        cap.release()
        if count == n:
            return path
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.partial{path.suffix}")
    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height))
    if not writer.isOpened():
        raise OSError(f"{tmp}: OpenCV cannot write mp4v")
    yy, xx = np.mgrid[0:height, 0:width]
    board = np.repeat((((xx // 40 + yy // 40) % 2) * 60 + 40).astype(np.uint8)[..., None], 3, axis=2)
    frame = np.empty_like(board)
    for i in range(n):
        frame[...] = board
        x, y = (i * 7) % (width - 200), (i * 3) % (height - 150)
        frame[y:y + 150, x:x + 200] = (50, 50, 200)
        cv2.rectangle(frame, (width - x - 150, height - y - 120), (width - x, height - y), (90, 200, 30), -1)
        writer.write(frame)
    writer.release()
    os.replace(tmp, path)
    return path


def bench_video_count(path: Path) -> dict:
    """Seconds :func:`video_file` takes to count the frames by grabbing vs trusting the container."""
    from jaxsal import datasets

    out = {}
    for exact in (True, False):
        t = time.perf_counter()
        seq = datasets.video_file(path, "1,1,10,10", count_frames=exact)
        out["count_s" if exact else "header_s"] = round(time.perf_counter() - t, 3)
        out["frames"] = seq.num_frames
    return out


def _vm(field: str) -> int:
    """``VmRSS`` / ``VmHWM`` of this process in bytes (``VmHWM`` resets at exec, unlike ru_maxrss)."""
    for ln in Path("/proc/self/status").read_text().splitlines():
        if ln.startswith(field + ":"):
            return int(ln.split()[1]) * 1024
    return 0


def child_stream(video: str, sleep: float, prefetch: int) -> dict:
    """In a fresh process: stream ``video`` through ``iter_chunks``; ``sleep`` seconds per chunk."""
    from jaxsal import datasets, frames

    base = _vm("VmRSS")
    t0 = time.perf_counter()
    seq = datasets.video_file(video, "1,1,10,10", count_frames=False)  # what a stream needs
    n, first = 0, None
    for c in frames.iter_chunks(seq, CHUNK, prefetch=prefetch):
        if first is None:
            first = time.perf_counter() - t0
        float(c[:, ::16, ::16].mean())  # touches the chunk, as a tracker's host-to-device copy would
        if sleep:
            time.sleep(sleep)
        n += len(c)
    wall = time.perf_counter() - t0
    return {"frames": n, "wall_s": round(wall, 2), "fps": round(n / wall, 1), "first_chunk_s": round(first, 3),
            "baseline_rss_mib": round(base / 2**20, 1), "peak_rss_mib": round(_vm("VmHWM") / 2**20, 1)}


def child_load(video: str) -> dict:
    """In a fresh process: :func:`load_frames` of the whole video into memory (the contrast)."""
    from jaxsal import datasets

    base = _vm("VmRSS")
    t0 = time.perf_counter()
    f = datasets.load_frames(datasets.video_file(video, "1,1,10,10", count_frames=False))
    wall = time.perf_counter() - t0
    return {"frames": len(f), "wall_s": round(wall, 2), "fps": round(len(f) / wall, 1),
            "baseline_rss_mib": round(base / 2**20, 1), "peak_rss_mib": round(_vm("VmHWM") / 2**20, 1)}


def child_track(video: str, mode: str) -> dict:
    """In a fresh process: ``jaxsal track VIDEO --init ... --out ...`` end to end (the user's command)."""
    import contextlib
    import io
    import re

    from jaxsal.cli import main as cli

    buf = io.StringIO()
    base = _vm("VmRSS")
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as d, contextlib.redirect_stdout(buf):
        rc = cli(["track", video, "--init", "1,1,200,150", "--mode", mode, "--out", str(Path(d) / "boxes.txt")])
    wall = time.perf_counter() - t0
    text = buf.getvalue()
    m = re.search(r"(\d+) frames, .*FPS (\d+) \(compile ([\d.]+)s\)", text)
    return {"rc": rc, "frames": int(m.group(1)), "wall_s": round(wall, 2), "reported_fps": int(m.group(2)),
            "compile_s": float(m.group(3)), "baseline_rss_mib": round(base / 2**20, 1),
            "peak_rss_mib": round(_vm("VmHWM") / 2**20, 1)}


def child_steady(video: str, mode: str, n: int) -> dict:
    """In a fresh process: the tracker's steady rate on the video's first ``n`` frames held in memory."""
    import itertools

    import jax
    import numpy as np

    from jaxsal import datasets, frames, presets
    from jaxsal.runner import run_sequence

    seq = datasets.video_file(video, "1,1,200,150", count_frames=False)
    arr = np.concatenate(list(itertools.islice(frames.iter_chunks(seq, CHUNK), -(-n // CHUNK))))[:n]
    config, params = presets.preset(mode)
    config = config.replace(chunk=frames.chunk_for(*arr.shape[1:3], config.chunk))  # the chunk `jaxsal track` picks
    res = run_sequence(jax.random.key(0), config, params, arr, seq.init_box)
    return {"frames": n, "steady_fps": round(res.fps, 1), "compile_s": round(res.compile_seconds, 2),
            "chunk": config.chunk}


def bench_track_cli(video: Path, mode: str, steady_frames: int = 320) -> dict:
    """``jaxsal track`` on the video (peak RSS, wall), beside the tracker's steady rate on frames in memory."""
    out = _in_child("track", str(video), mode)
    steady = _in_child("steady", str(video), mode, str(steady_frames))
    ideal = out["frames"] / steady["steady_fps"]
    out.update(mode=mode, steady_fps=steady["steady_fps"], chunk=steady["chunk"], ideal_s=round(ideal, 2),
               over_ideal=round((out["wall_s"] - out["compile_s"]) / ideal - 1, 4))
    return out


def _in_child(*argv: str) -> dict:
    env = {**os.environ, "JAX_PLATFORMS": os.environ.get("JAX_PLATFORMS", "cpu")}
    res = subprocess.run([sys.executable, __file__, "--child", *argv], capture_output=True, text=True, env=env)
    if res.returncode != 0:
        raise RuntimeError(f"child {argv} failed: {res.stderr.strip()[-2000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def bench_stream_rss(video: Path, consumer_fps: float | None, prefetch: int = 2) -> dict:
    """Peak RSS and wall time of one stream in a fresh process (``consumer_fps=None``: no work)."""
    sleep = 0.0 if consumer_fps is None else CHUNK / consumer_fps
    out = _in_child("stream", str(video), str(sleep), str(prefetch))
    out.update(consumer="none" if consumer_fps is None else f"sleeps {1000 * sleep:.0f} ms / chunk "
               f"({consumer_fps:g} FPS)", prefetch=prefetch)
    if consumer_fps is not None:
        ideal = out["frames"] / consumer_fps
        out["ideal_s"] = round(ideal, 2)
        out["over_ideal"] = round(out["wall_s"] / ideal - 1, 4)
    return out


def _table(rows: list[dict], cols: list[tuple[str, str]]) -> list[str]:
    lines = ["| " + " | ".join(h for h, _ in cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(str(r.get(k, "")) for _, k in cols) + " |" for r in rows]
    return lines


def write_report(res: dict, out: Path) -> None:
    env, v = res["env"], res["sweep"]
    md = ["# Frame stream and cache benchmark (issue 14, I/O)", "",
          f"`python experiments/bench_stream.py{' --quick' if res['quick'] else ''}` on {env['machine']}; "
          f"Python {env['python']}, NumPy {env['numpy']}, OpenCV {env['opencv']}; source {env['source']} "
          f"(working tree with uncommitted work), {env['date']}; load average {env['loadavg_start']} at the start, "
          f"{env['loadavg_end']} at the end; {res['wall_s']:.0f} s in all. Chunks of {CHUNK} frames, prefetch 2.",
          "", "## Decode throughput (frames/s, median of "
          f"{res['repeats']} after a warm-up; files in the page cache)", ""]
    md += _table(res["decode"], [("sequence", "sequence"), ("size", "size"), ("frames", "frames"),
                                 ("JPEG MiB", "jpeg_mib"), ("default workers", "workers"),
                                 ("JPEG, default", "jpeg_fps"), ("JPEG, 1 worker", "jpeg_1worker_fps"),
                                 ("JPEG, 2 workers", "jpeg_2workers_fps"), ("cache MiB", "cache_mib"),
                                 ("cache read", "cache_fps"), ("decode ms/frame", "decode_ms_per_frame")])
    md += ["", "## Does a sweep need the cache?", ""]
    if "rows" in v:
        md += [f"A sweep at P = {v['p']} spends {v['sweep_ms_per_frame']} ms per sequence frame "
               f"({v['sweep_source']}; its features are computed once per chunk for all configurations, "
               "and each sequence is decoded once per sweep call).", ""]
        md += _table(v["rows"], [("size", "size"), ("decode ms/frame", "decode_ms_per_frame"),
                                 ("share of sweep time if not overlapped", "share_pct"),
                                 ("cache would save ms/frame", "cache_would_save_ms_per_frame"),
                                 (f"over {v['threshold']:.0%}", "cache_pays")])
        pays = [r["size"] for r in v["rows"] if r["cache_pays"]]
        rest = [f"{r['size']} ({r['share_unhidden']:.1%})" for r in v["rows"] if not r["cache_pays"]]
        md += ["", f"**Verdict** (the cache is worth it where decoding adds more than {v['threshold']:.0%} to a "
               f"P = {v['p']} sweep, not overlapped): "
               + (f"for {', '.join(pays)} sequences read again by later sweep calls or rounds the cache pays "
                  "(`cache=True`); " if pays else "")
               + (f"at {', '.join(rest)} a sweep does not need it. " if rest else "")
               + "Each sweep call decodes a sequence once whatever P, and streamed with `iter_chunks` the "
               "decoding runs beside the compute where a core is free, so the cache is opt-in, never the default. "
               "(Not measured: a GPU sweep spends far less per frame, so there decoding matters more; "
               "`default_workers()` gives it up to 8 threads.)"]
    else:
        md += [v["note"]]
    c = res["count"]
    md += ["", "## Counting a video's frames", "",
           f"`video_file` on the {c['frames']}-frame 1280x720 mp4v: counting by grabbing {c['count_s']} s, "
           f"trusting the container's count (`count_frames=False`) {c['header_s']} s.", "",
           "## Peak RSS and wall time of streaming a 1280x720 video", "",
           "A fresh process per row; peak RSS is `VmHWM` (includes importing jaxsal, i.e. JAX), baseline is "
           "`VmRSS` after the imports."
           " `over ideal` = wall / (frames / consumer FPS) - 1: the time decoding adds to a consumer "
           "that works at that rate (decode hidden behind compute when near 0).", ""]
    md += _table(res["rss"], [("frames", "frames"), ("consumer", "consumer"), ("wall s", "wall_s"),
                              ("frames/s", "fps"), ("first chunk s", "first_chunk_s"), ("ideal s", "ideal_s"),
                              ("over ideal", "over_ideal"), ("baseline RSS MiB", "baseline_rss_mib"),
                              ("peak RSS MiB", "peak_rss_mib")])
    if res.get("load"):
        md += ["", f"For contrast, `load_frames` of the {res['load']['frames']} frames into memory: peak RSS "
               f"{res['load']['peak_rss_mib']} MiB, {res['load']['wall_s']} s."]
    if res.get("track"):
        md += ["", f"## `jaxsal track` end to end (mode {res['track'][0]['mode']}, N = 256)", "",
               "Each run in a fresh process: the user's command on the generated 1280x720 video, frames decoded in the "
               "background while the tracker runs, boxes written at the end (*wall* from the command's start, "
               "JAX's import included); *reported FPS*: the tracker's rate that `jaxsal track` prints (frames "
               "decoded beside it); *steady FPS*: the same tracker (same chunk) on the video's first frames held in "
               "memory (no decoding); *ideal*: frames / steady FPS; *over ideal*: (wall - compile) / ideal - 1.", ""]
        md += _table(res["track"], [("frames", "frames"), ("chunk", "chunk"), ("wall s", "wall_s"), ("compile s", "compile_s"),
                                    ("reported FPS", "reported_fps"), ("steady FPS", "steady_fps"), ("ideal s", "ideal_s"),
                                    ("over ideal", "over_ideal"),
                                    ("peak RSS MiB", "peak_rss_mib")])
    md += ["", "## Targets", ""]
    md += [f"- {t['what']}: {t['measured']} — **{'met' if t['met'] else 'not met'}**" for t in res["targets"]]
    out.with_suffix(".md").write_text("\n".join(md) + "\n")
    out.with_suffix(".json").write_text(json.dumps(res, indent=1) + "\n")


def _targets(res: dict) -> list[dict]:
    paced = [r for r in res["rss"] if "ideal_s" in r]
    short, long_ = paced[0], paced[-1]
    peak = max(r["peak_rss_mib"] for r in res["rss"])
    ratio = long_["peak_rss_mib"] / short["peak_rss_mib"]
    return [
        {"what": f"peak RSS of a stream independent of length ({short['frames']} vs {long_['frames']} frames "
                 "within 10 %)", "measured": f"{short['peak_rss_mib']} vs {long_['peak_rss_mib']} MiB "
                 f"({ratio - 1:+.1%})", "met": abs(ratio - 1) <= 0.10},
        {"what": "peak RSS <= 1.5 GB", "measured": f"{peak} MiB at most", "met": peak * 2**20 <= 1.5e9},
        {"what": f"decode hidden behind a {short['consumer']} consumer (within 10 %)",
         "measured": ", ".join(f"{r['frames']} frames {r['over_ideal']:+.1%}" for r in paced),
         "met": all(r["over_ideal"] <= 0.10 for r in paced)},
        {"what": "nothing written to disk by a stream by default", "measured": res["disk_default"],
         "met": res["disk_default"] == "nothing written"},
    ] + _track_targets(res.get("track", []))


def _track_targets(runs: list[dict]) -> list[dict]:
    if len(runs) < 2:
        return []
    short, long_ = runs[0], runs[-1]
    ratio = long_["peak_rss_mib"] / short["peak_rss_mib"]
    return [
        {"what": f"`jaxsal track` peak RSS independent of length ({short['frames']} vs {long_['frames']} frames within 10 %)",
         "measured": f"{short['peak_rss_mib']} vs {long_['peak_rss_mib']} MiB ({ratio - 1:+.1%})", "met": abs(ratio - 1) <= 0.10},
        {"what": "`jaxsal track` peak RSS <= 1.5 GB", "measured": f"{max(r['peak_rss_mib'] for r in runs)} MiB at most",
         "met": max(r["peak_rss_mib"] for r in runs) * 2**20 <= 1.5e9},
        {"what": f"`jaxsal track` wall time, compile apart, within 10 % of the steady rate ({short['frames']} frames)",
         "measured": f"{short['wall_s'] - short['compile_s']:.1f} s vs {short['ideal_s']} s at {short['steady_fps']} FPS "
                     f"({short['over_ideal']:+.1%})", "met": short["over_ideal"] <= 0.10},
    ]


def _disk_default(video: Path) -> str:
    """Streams the video with the cache root pointed at an empty folder; what appears there."""
    from jaxsal import datasets, frames

    with tempfile.TemporaryDirectory() as root:
        old = os.environ.get("JAXSAL_CACHE")
        os.environ["JAXSAL_CACHE"] = root
        try:
            seq = datasets.video_file(video, "1,1,10,10", count_frames=False)
            for _ in frames.iter_chunks(seq, CHUNK):
                pass
            datasets.load_frames(datasets.image_folder(DATA / SEQUENCES[1] / "img", "1,1,10,10"))
        finally:
            if old is None:
                os.environ.pop("JAXSAL_CACHE")
            else:
                os.environ["JAXSAL_CACHE"] = old
        files = [p for p in Path(root).rglob("*")]
        return "nothing written" if not files else f"{len(files)} files: {files[:3]}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="150 / 1,500 frames, 1 repeat, report in /tmp")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--consumer-fps", type=float, default=136.0, help="the tracker's steady rate to model")
    ap.add_argument("--video-dir", type=Path, default=Path(tempfile.gettempdir()) / "jaxsal-bench-stream")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--mode", default="full", help="the preset jaxsal track runs (default: the default tracker)")
    ap.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        kind, *rest = args.child
        if kind == "stream":
            res = child_stream(rest[0], float(rest[1]), int(rest[2]))
        elif kind == "track":
            res = child_track(rest[0], rest[1])
        elif kind == "steady":
            res = child_steady(rest[0], rest[1], int(rest[2]))
        else:
            res = child_load(rest[0])
        print(json.dumps(res))
        return 0
    t0 = time.perf_counter()
    repeats = 1 if args.quick else args.repeats
    lengths = (150, 1500) if args.quick else (1500, 15000)
    out = args.out or (Path(tempfile.gettempdir()) / "bench_stream" if args.quick else HERE / "results" / "bench_stream")
    res = {"quick": args.quick, "repeats": repeats, "chunk": CHUNK, "env": environment()}
    print("decode throughput ...", flush=True)
    res["decode"] = [bench_decode(DATA / s, repeats) for s in SEQUENCES]
    res["sweep"] = sweep_verdict(res["decode"])
    videos = {}
    for n in lengths:
        print(f"video of {n} frames ...", flush=True)
        videos[n] = make_video(args.video_dir / f"synthetic-1280x720-{n}.mp4", n)
    res["count"] = bench_video_count(videos[lengths[0]])
    res["rss"] = []
    for n in lengths:
        for fps in (None, args.consumer_fps):
            print(f"stream {n} frames, consumer {fps} ...", flush=True)
            res["rss"].append(bench_stream_rss(videos[n], fps))
    res["load"] = _in_child("load", str(videos[lengths[0]]))
    res["track"] = []
    for n in lengths:
        print(f"jaxsal track on {n} frames ...", flush=True)
        res["track"].append(bench_track_cli(videos[n], args.mode))
    res["disk_default"] = _disk_default(videos[lengths[0]])
    res["env"]["loadavg_end"] = [round(x, 2) for x in os.getloadavg()]
    res["wall_s"] = round(time.perf_counter() - t0, 1)
    res["targets"] = _targets(res)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_report(res, out)
    print(out.with_suffix(".md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
