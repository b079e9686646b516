"""The ``jaxsal`` command line: ``demo``, ``track``, ``eval``, ``sweep``, ``saliency``.

Every bad input (missing or unreadable files, malformed ground truth, a bad
``--init``, out-of-range options) ends with one line ``jaxsal: error: ...``
naming the file or flag, and exit status 2, never a traceback. Result files are
written atomically, so an interrupted run never leaves half a file.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

__all__ = ["main"]

EXIT_USAGE = 2


class CLIError(Exception):
    """A user-facing error: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``jaxsal: error: ...``, exit 2), no usage dump."""

    def error(self, message):
        self.exit(EXIT_USAGE, f"jaxsal: error: {message} (see {self.prog} --help)\n")


def _int_at_least(flag, low):
    """argparse type: an integer >= ``low``, with a one-line message naming ``flag``."""

    def parse(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag} must be an integer, got {text!r}") from None
        if v < low:
            raise argparse.ArgumentTypeError(f"{flag} must be >= {low}, got {v}")
        return v

    return parse


def _positive_int(flag):
    return _int_at_least(flag, 1)


def _nonneg_int(flag):
    return _int_at_least(flag, 0)


def _init_box(text):
    from jaxsal.datasets import parse_box

    try:
        return parse_box(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--init: {exc}") from None


def _parser() -> argparse.ArgumentParser:
    from jaxsal.config import TRACKER_MODES

    MODES = tuple(TRACKER_MODES)

    p = _Parser(prog="jaxsal", description="Visual-saliency + ASVM particle-filter tracking (Chen et al. 2013) in JAX.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def common(sp, default_mode="full"):
        sp.add_argument("--particles", type=_positive_int("--particles"), default=256, help="particle count N (default 256)")
        sp.add_argument("--seed", type=_nonneg_int("--seed"), default=0, help="random seed (default 0)")
        sp.add_argument("--mode", choices=MODES, default=default_mode,
                        help=f"tracker mode: color, saliency, fused (eq. 10), asvm (+ASVM), full (+saliency re-detection); default {default_mode}")

    d = sub.add_parser("demo", help="track a built-in synthetic clip, write an annotated video, print its AUC")
    d.add_argument("--out", default="jaxsal-demo", help="output folder (default ./jaxsal-demo)")
    d.add_argument("--frames", type=_positive_int("--frames"), default=120, help="clip length (default 120)")
    common(d)

    t = sub.add_parser("track", help="track one target in a sequence folder, image folder or video")
    t.add_argument("input", help="OTB/VOT sequence folder, image folder, or video file")
    t.add_argument("--init", type=_init_box, help="initial box x,y,w,h (OTB 1-based); needed without ground truth")
    t.add_argument("--target", type=_positive_int("--target"), help="target K of a multi-target folder (groundtruth_rect.K.txt)")
    t.add_argument("--out", help="write boxes here (one x,y,w,h line per frame)")
    t.add_argument("--video", help="write an annotated video here (.mp4 or .avi)")
    common(t)

    e = sub.add_parser("eval", help="track every target of a dataset folder and score it (OTB one-pass)")
    e.add_argument("dataset", help="folder of sequences (OTB layout)")
    e.add_argument("--mode", choices=MODES, nargs="+", default=["full"], help="modes to evaluate (default full)")
    e.add_argument("--results", default="results", help="results folder (default ./results)")
    e.add_argument("--particles", type=_positive_int("--particles"), default=256)
    e.add_argument("--seed", type=_nonneg_int("--seed"), default=0)
    e.add_argument("--sequences", nargs="+", help="only these targets (names as listed)")
    e.add_argument("--plot", metavar="DIR", help="write OTB-style success / precision plots (overall and per attribute) here; needs matplotlib")

    w = sub.add_parser("sweep", help="evaluate many tracker configurations (grid or random search) on a dataset folder")
    w.add_argument("dataset", help="folder of sequences (OTB layout)")
    w.add_argument("--grid", required=True, metavar="FILE", help="sweep file (TOML; see examples/sweep.toml)")
    w.add_argument("--random", type=_positive_int("--random"), metavar="K", help="sample K configurations instead of the grid")
    w.add_argument("--seed", type=_nonneg_int("--seed"), default=0, help="seed of --random (the tracker's is tracker_seed in the file)")
    w.add_argument("--out", default="sweep", help="results folder (default ./sweep); a rerun skips what is done there")
    w.add_argument("--batch", type=_positive_int("--batch"), help="configurations per compiled call (default: the file's batch)")
    w.add_argument("--top", type=_positive_int("--top"), default=5, help="print the best K configurations (default 5)")
    w.add_argument("--per-frame", action="store_true", help="also store per-frame IoU of every (configuration, sequence)")
    w.add_argument("--plot", metavar="DIR", help="write the mean metric against each swept parameter here; needs matplotlib")
    w.add_argument("--distributed", action="store_true",
                   help="join a multi-process JAX job (jax.distributed.initialize; SLURM and other clusters are detected)")
    w.add_argument("--coordinator", type=_host_port, metavar="HOST:PORT", help="with --distributed: process 0's address (default: detected, or $JAX_COORDINATOR_ADDRESS)")
    w.add_argument("--num-processes", type=_positive_int("--num-processes"), help="with --distributed: the number of processes")
    w.add_argument("--process-id", type=_nonneg_int("--process-id"), help="with --distributed: this process's id")

    s = sub.add_parser("saliency", help="write the colour, intensity, motion and fused saliency maps (eqs. 6-9)")
    s.add_argument("input", nargs="?", help="image, video, or frame folder (default: a built-in synthetic clip)")
    s.add_argument("--out", default="jaxsal-saliency", help="output folder (default ./jaxsal-saliency)")
    s.add_argument("--frames", type=_positive_int("--frames"), default=8, help="frames to process from a clip (default 8)")
    return p


# --------------------------------------------------------------------------- commands


def _config_params(args, mode=None, *, record_particles=False):
    from jaxsal.config import TrackerParams, config_for

    return config_for(mode or args.mode, n_particles=args.particles, record_particles=record_particles), TrackerParams()


def _enable_compile_cache(every: bool = False):
    """JAX's persistent compilation cache, so a second run of the same shapes compiles nothing
    (``every``: cache even programs that compile in under a second, as a sweep wants)."""
    import jax

    from jaxsal.datasets import cache_root

    path = os.environ.get("JAXSAL_JAX_CACHE") or str(cache_root() / "xla")
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0 if every else 1.0)


def _annotated(frames, res, gt=None, *, inset=True, particles=True, chunk=32):
    """Annotated RGB frames; with ``inset`` the fused saliency map (eq. 9) top-right; with
    ``particles`` each frame's particle centres, sized by weight, when ``res.info`` recorded
    them (``TrackerConfig.record_particles``)."""
    from jaxsal.saliency import fused_saliency_batch
    from jaxsal.video import draw_frame

    cloud, weights = (res.info.particles, res.info.particle_weights) if particles else (None, None)
    prev = None
    for start in range(0, len(frames), chunk):
        block = frames[start : start + chunk]
        maps = None
        if inset:
            maps, prev = fused_saliency_batch(block, prev)
            maps = np.asarray(maps)
        for i, f in enumerate(block):
            t = start + i
            yield draw_frame(f, res.boxes[t], confidence=float(res.info.confidence[t]), lost=bool(res.info.lost[t]),
                             gt=None if gt is None else gt[t], saliency=None if maps is None else maps[i],
                             particles=None if cloud is None else cloud[t],
                             particle_weights=None if weights is None else weights[t], index=t + 1)


def cmd_demo(args) -> int:
    import jax

    from jaxsal import metrics
    from jaxsal.runner import run_sequence
    from jaxsal.synthetic import synthetic_clip
    from jaxsal.video import write_video

    clip = synthetic_clip(seed=0, n_frames=args.frames)
    config, params = _config_params(args, record_particles=True)  # the video draws them
    res = run_sequence(jax.random.key(args.seed), config, params, clip.frames, clip.boxes[0])
    ev = metrics.evaluate(res.boxes, clip.boxes, res.frame_times)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    video = write_video(out / "demo.mp4", _annotated(clip.frames, res, clip.boxes), fps=25)
    metrics.write_results(out, f"jaxsal-{args.mode}", "synthetic", res.boxes, res.frame_times)
    print(f"synthetic clip: {len(clip.frames)} frames {clip.frames.shape[2]}x{clip.frames.shape[1]}, mode {args.mode}, N={args.particles}")
    print(f"AUC {ev['auc']:.3f}  P@20 {ev['precision_20']:.3f}  FPS {res.fps:.0f} (compile {res.compile_seconds:.1f}s)")
    print(f"annotated video: {video}")
    return 0


def _write_boxes(path, boxes):
    from jaxsal.metrics import atomic_write_text

    atomic_write_text(Path(path), "".join(f"{x:.3f},{y:.3f},{w:.3f},{h:.3f}\n" for x, y, w, h in boxes))


def cmd_track(args) -> int:
    import jax

    from jaxsal import datasets, metrics
    from jaxsal.runner import run_sequence

    seq = datasets.open_input(args.input, args.init, target=args.target)
    frames = datasets.load_frames(seq)
    from jaxsal.tracker import check_box

    try:
        check_box(seq.init_box, *frames.shape[1:3])
    except ValueError as exc:
        raise CLIError(f"{'--init' if args.init is not None else args.input}: initial {exc}") from None
    # Only the annotated video needs the particles (T x N x 5 floats): record them just then.
    config, params = _config_params(args, record_particles=bool(args.video))
    res = run_sequence(jax.random.key(args.seed), config, params, frames, seq.init_box)
    print(f"{seq.name}: {len(frames)} frames, mode {args.mode}, N={args.particles}: FPS {res.fps:.0f} (compile {res.compile_seconds:.1f}s), "
          f"lost in {int(np.sum(res.info.lost))} frames")
    if seq.groundtruth is not None:
        ev = metrics.evaluate(res.boxes, seq.groundtruth)
        print(f"AUC {ev['auc']:.3f}  P@20 {ev['precision_20']:.3f}")
    if args.out:
        _write_boxes(args.out, res.boxes)
        print(f"boxes: {args.out}")
    if args.video:
        from jaxsal.video import write_video

        write_video(args.video, _annotated(frames, res, seq.groundtruth), fps=25)
        print(f"annotated video: {args.video}")
    return 0


def _select(seqs, names, where: str, dataset):
    """The sequences named (all when ``names`` is empty); a one-line error for names the dataset lacks."""
    if not names:
        return seqs
    have = {s.name for s in seqs}
    missing = [n for n in names if n not in have]
    if missing:
        raise CLIError(f"{where}: not in {dataset}: {', '.join(missing)}")
    return [s for s in seqs if s.name in set(names)]


def cmd_eval(args) -> int:
    import jax
    from tqdm import tqdm

    from jaxsal import datasets, metrics
    from jaxsal.runner import run_sequence

    seqs = _select(datasets.list_sequences(args.dataset), args.sequences, "--sequences", args.dataset)
    if args.plot:
        from jaxsal.plots import PlotUnavailable, _pyplot

        try:
            _pyplot()  # fail before the work, not after it
        except PlotUnavailable as exc:
            raise CLIError(f"--plot: {exc}") from None
    results = Path(args.results)
    attrs = {s.name: list(s.attributes) for s in seqs}
    report = {"dataset": str(args.dataset), "particles": args.particles, "seed": args.seed, "trackers": {}}
    jobs = [(m, s) for m in args.mode for s in seqs]
    per = {m: {} for m in args.mode}
    bar = tqdm(jobs, desc="eval", unit="seq", file=sys.stderr, disable=None)
    for mode, seq in bar:
        bar.set_postfix_str(f"{mode} {seq.name}")
        frames = datasets.load_frames(seq)
        config, params = _config_params(args, mode)
        res = run_sequence(jax.random.key(args.seed), config, params, frames, seq.init_box)
        name = f"jaxsal-{mode}"
        metrics.write_results(results, name, seq.name, res.boxes, res.frame_times)
        ev = metrics.evaluate(res.boxes, seq.groundtruth, res.frame_times)
        ev["compile_seconds"] = res.compile_seconds
        ev["fps"] = res.fps
        per[mode][seq.name] = ev
    bar.close()
    for mode in args.mode:
        name = f"jaxsal-{mode}"
        summary = metrics.summarize(per[mode], attrs)
        report["trackers"][name] = {"per_sequence": per[mode], "summary": summary}
        print(f"\n{name}")
        print(f"{'sequence':<28}{'AUC':>7}{'P@20':>7}{'FPS':>8}")
        for sname, ev in per[mode].items():
            print(f"{sname:<28}{ev['auc']:7.3f}{ev['precision_20']:7.3f}{ev['fps']:8.0f}")
        mean_fps = float(np.mean([ev["fps"] for ev in per[mode].values()]))
        print(f"{'mean':<28}{summary['mean']['auc']:7.3f}{summary['mean']['precision_20']:7.3f}{mean_fps:8.0f}")
    path = metrics.write_report(results / "report.json", report)
    if args.plot:
        from jaxsal.plots import otb_plots

        summaries = {name: t["summary"] for name, t in report["trackers"].items()}
        written = otb_plots({n: s["mean"] for n, s in summaries.items()}, args.plot)
        codes = sorted({c for s in summaries.values() for c in s["per_attribute"]})
        for c in codes:
            group = {n: s["per_attribute"][c] for n, s in summaries.items() if c in s["per_attribute"]}
            written += otb_plots(group, args.plot, title=c, prefix=f"{c}_")
        print(f"plots: {len(written)} PNG files in {args.plot}")
    print(f"\nresults: {results}/<tracker>/<seq>.txt; report: {path}")
    return 0


def _start_distributed(args) -> None:
    """``jax.distributed.initialize`` (gloo collectives on CPU) from the flags or the environment."""
    import jax

    if not args.distributed:
        if args.coordinator or args.num_processes or args.process_id is not None:
            raise CLIError("--coordinator, --num-processes and --process-id need --distributed")
        return
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    try:
        jax.distributed.initialize(args.coordinator, num_processes=args.num_processes, process_id=args.process_id)
    except Exception as exc:  # noqa: BLE001 - whatever the runtime raises, the user gets one line
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CLIError(f"--distributed: cannot start: {msg}") from None


def _writable(flag: str, folder: Path) -> None:
    """Create ``folder`` and check a file can be written there (one-line error otherwise)."""
    import tempfile

    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".probe-"):
            pass
    except OSError as exc:
        raise CLIError(f"{flag} {folder}: cannot write there: {exc.strerror or exc}") from None


def _host_port(text: str) -> str:
    """argparse type of ``--coordinator``: ``HOST:PORT``."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(f"--coordinator must be HOST:PORT, got {text!r}")
    return text


def cmd_sweep(args) -> int:
    import jax
    from tqdm import tqdm

    from jaxsal import datasets, sweep, sweepfile
    from jaxsal.config import config_for

    spec = sweepfile.load_sweep(args.grid)  # a bad file fails before JAX starts
    if args.random is not None and args.random > sweepfile.MAX_CONFIGURATIONS:
        raise CLIError(f"--random: at most {sweepfile.MAX_CONFIGURATIONS} configurations, got {args.random}")
    configs = sweepfile.configurations(spec, args.random, args.seed)
    valid, bad = sweepfile.split_valid(configs)
    if args.plot:
        from jaxsal.plots import PlotUnavailable, _pyplot

        try:
            _pyplot()
        except PlotUnavailable as exc:
            raise CLIError(f"--plot: {exc}") from None
    for flag, folder in (("--out", args.out), ("--plot", args.plot)):
        if folder:
            _writable(flag, Path(folder))  # fail before the work, not after it
    seqs = _select(datasets.list_sequences(args.dataset), spec.sequences, f"{args.grid}: [sweep] sequences", args.dataset)
    _start_distributed(args)
    lead = jax.process_index() == 0
    say = print if lead else (lambda *a, **k: None)
    for _, _, reason in bad:
        say(f"jaxsal: skipped {reason}", file=sys.stderr)
    if not valid:
        raise CLIError(f"{args.grid}: every configuration is invalid ({len(bad)} skipped)")
    rows = [c for _, c in valid]
    config = config_for(spec.mode, n_particles=spec.particles)
    key = jax.random.key(spec.tracker_seed)
    params = sweep.stack_params(rows)
    batch = args.batch or spec.batch
    mesh = sweep.config_mesh()
    out = Path(args.out)
    say(f"sweep: {len(rows)} configurations x {len(seqs)} sequences, mode {spec.mode}, N={spec.particles}, "
        f"batch {batch}, {mesh.devices.size} device(s) in {jax.process_count()} process(es)")
    bar = tqdm(total=0, desc="sweep", unit="cfg-frame", unit_scale=True, file=sys.stderr, disable=None if lead else True)

    def plan(todo, done):
        bar.total = todo
        bar.refresh()
        if done:
            say(f"resuming: {done} configuration-frames already in {out}/runs", file=sys.stderr)

    res = sweep.evaluate_params(key, config, params, seqs, mesh=mesh, batch=batch, per_frame=args.per_frame,
                                store=out, progress=bar.update, on_sequence=lambda n: bar.set_postfix_str(n), on_plan=plan)
    bar.close()
    if res.stats.duplicates:
        say(f"jaxsal: {res.stats.duplicates} configurations repeat an earlier one; each ran once", file=sys.stderr)
    table = sweep.table(res, rows, metric=spec.metric)
    for r in table:  # rows carry the file's configuration index, not the valid-list position
        r["config"] = valid[r["config"]][0]
    st = res.stats
    extra = {
        "dataset": str(args.dataset), "sweep_file": str(args.grid), "mode": spec.mode, "particles": spec.particles,
        "tracker_seed": spec.tracker_seed, "random": args.random, "seed": args.seed, "metric": spec.metric,
        "swept": list(spec.swept), "sequences": res.sequences, "devices": int(mesh.devices.size),
        "processes": jax.process_count(), "stats": st.as_dict(),
        "skipped": [{"config": i, "params": c, "reason": why} for i, c, why in bad],
    }
    if lead:
        csv_path, json_path = sweep.write_tables(out, table, extra)
    m = f"mean_{spec.metric}"
    say(f"\n{'rank':>4} {'config':>6} {'AUC':>6} {'P@20':>6}  parameters")
    for r in table[: args.top]:
        say(f"{r['rank']:>4} {r['config']:>6} {r['mean_auc']:6.3f} {r['mean_precision_20']:6.3f}  "
            f"{sweepfile.describe({k: r[k] for k in spec.order})}")
    say(f"\nbest by {m}: config {table[0]['config']} ({table[0][m]:.3f})")
    say(f"compile {st.compile_seconds:.1f}s ({st.programs} programs, {st.cache_hits} from the persistent cache), "
        f"run {st.run_seconds:.1f}s ({st.config_frames} configuration-frames"
        f"{f', {st.config_frames / st.run_seconds:.0f}/s' if st.config_frames and st.run_seconds > 0 else ''})")
    if lead:
        if args.plot:
            from jaxsal.plots import sweep_plots

            written = sweep_plots(table, list(spec.swept), args.plot, metric=spec.metric)
            say(f"plots: {len(written)} PNG files in {args.plot}")
        say(f"results: {csv_path}, {json_path}")
    return 0


def cmd_saliency(args) -> int:
    import cv2

    from jaxsal import datasets
    from jaxsal.saliency import saliency_maps
    from jaxsal.synthetic import synthetic_clip

    if args.input is None:
        frames = synthetic_clip(seed=0, n_frames=args.frames).frames
        name = "synthetic"
    else:
        p = Path(args.input)
        if p.is_file() and p.suffix.lower() in datasets.IMAGE_EXTENSIONS:
            frames = datasets.decode_image(p)[None]
        else:
            seq = datasets.open_input(p, "1,1,1,1")
            frames = datasets.load_frames(seq)[: args.frames]
        name = p.stem
    maps, _ = saliency_maps(frames)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    written = 0
    for t in range(frames.shape[0]):
        for kind in ("color", "intensity", "motion", "fused"):
            m = np.asarray(getattr(maps, kind)[t])
            img = (np.clip(m, 0, 1) * 255 + 0.5).astype(np.uint8)
            img = cv2.resize(img, (frames.shape[2], frames.shape[1]), interpolation=cv2.INTER_LINEAR)
            target = out / f"{name}_{t + 1:04d}_{kind}.png"
            if not cv2.imwrite(str(target), img):
                raise CLIError(f"{target}: cannot write image")
            written += 1
    print(f"{written} maps ({frames.shape[0]} frames x colour/intensity/motion/fused) in {out}")
    return 0


# --------------------------------------------------------------------------- entry point


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``jaxsal`` console script; returns the exit status."""
    parser = _parser()
    args = parser.parse_args(argv)
    from jaxsal.datasets import DataError

    commands = {"demo": cmd_demo, "track": cmd_track, "eval": cmd_eval, "sweep": cmd_sweep, "saliency": cmd_saliency}
    try:
        if args.command != "saliency":
            _enable_compile_cache(every=args.command == "sweep")
        return commands[args.command](args)
    except (DataError, CLIError) as exc:
        print(f"jaxsal: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("jaxsal: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
