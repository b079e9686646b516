"""``jaxsal demo`` and ``jaxsal track``: one video, one or several targets, streamed."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxsal.cli.common import (
    CLIError,
    add_param_options,
    add_tracker_options,
    chosen_params,
    config_params,
    init_box,
    params_record,
    positive_int,
    target_paths,
    writable,
    write_boxes,
)

__all__ = ["add_parsers", "COMMANDS", "Annotator", "params_path"]


def add_parsers(sub) -> None:
    d = sub.add_parser("demo", help="track a built-in synthetic clip, write an annotated video, print its AUC")
    d.add_argument("--out", default="jaxsal-demo", help="output folder (default ./jaxsal-demo)")
    d.add_argument("--frames", type=positive_int("--frames"), default=120, help="clip length (default 120)")
    add_tracker_options(d)

    t = sub.add_parser("track", help="track one target (or several) in a sequence folder, image folder or video")
    t.add_argument("input", help="OTB/VOT sequence folder, image folder, or video file")
    t.add_argument("--init", type=init_box, action="append",
                   help="initial box x,y,w,h (OTB 1-based); needed without ground truth; repeat it to track several targets at once")
    t.add_argument("--target", type=positive_int("--target"), help="target K of a multi-target folder (groundtruth_rect.K.txt)")
    t.add_argument("--out", help="write boxes here (one x,y,w,h line per frame; with several --init, OUT.1.txt, OUT.2.txt, ...)")
    t.add_argument("--video", help="write an annotated video here (.mp4 or .avi)")
    add_tracker_options(t)
    add_param_options(t)


class Annotator:
    """Draws tracked segments as they come (:func:`jaxsal.runner.run_sequence`'s ``on_segment``):
    the box (red when lost), the ground truth, the particle cloud of the first target when
    recorded, the fused saliency map (eq. 9) top-right; several targets together."""

    def __init__(self, write, gt=None):
        self.write, self.gt, self.prev = write, gt, None

    def __call__(self, seg) -> None:
        from jaxsal.saliency import fused_saliency_batch
        from jaxsal.video import draw_frame

        info = seg.info
        multi = np.ndim(info.confidence) == 2
        boxes = np.asarray(info.box) if multi else np.asarray(info.box)[None]
        conf = np.asarray(info.confidence).reshape(boxes.shape[0], -1)
        lost = np.asarray(info.lost).reshape(boxes.shape[0], -1)
        cloud, weights = info.particles, info.particle_weights
        if multi and cloud is not None:
            cloud, weights = cloud[0], weights[0]
        maps, self.prev = fused_saliency_batch(seg.frames, self.prev)
        maps = np.asarray(maps)
        for i, f in enumerate(seg.frames):
            t = seg.start + i
            self.write(draw_frame(f, boxes[0, i], confidence=float(conf[0, i]), lost=bool(lost[0, i]),
                                  gt=None if self.gt is None else self.gt[t], saliency=maps[i],
                                  particles=None if cloud is None else cloud[i],
                                  particle_weights=None if weights is None else weights[i], index=t + 1,
                                  others=[(boxes[j, i], bool(lost[j, i])) for j in range(1, boxes.shape[0])]))


def cmd_demo(args) -> int:
    import jax

    from jaxsal import metrics
    from jaxsal.runner import run_sequence
    from jaxsal.synthetic import synthetic_clip
    from jaxsal.video import video_writer

    clip = synthetic_clip(seed=0, n_frames=args.frames)
    config, params = config_params(args, record_particles=True)  # the video draws them
    out = Path(args.out)
    video = out / "demo.mp4"
    with video_writer(video, clip.frames.shape[2], clip.frames.shape[1], fps=25) as write:
        res = run_sequence(jax.random.key(args.seed), config, params, clip.frames, clip.boxes[0],
                           on_segment=Annotator(write, clip.boxes))
    ev = metrics.evaluate(res.boxes, clip.boxes, res.frame_times)
    metrics.write_results(out, f"jaxsal-{args.mode}", "synthetic", res.boxes, res.frame_times)
    print(f"synthetic clip: {len(clip.frames)} frames {clip.frames.shape[2]}x{clip.frames.shape[1]}, mode {args.mode}, N={args.particles}")
    print(f"AUC {ev['auc']:.3f}  P@20 {ev['precision_20']:.3f}  FPS {res.fps:.0f} with the video drawn "
          f"(compile {res.compile_seconds:.1f}s)")
    print(f"annotated video: {video}")
    return 0


def cmd_track(args) -> int:
    import contextlib

    import jax

    from jaxsal import datasets, metrics
    from jaxsal import frames as frames_mod
    from jaxsal.runner import run_sequence
    from jaxsal.tracker import check_box

    chosen = chosen_params(args)  # a bad --param / --params fails before any work
    config_params(args, chosen=chosen)
    inits = args.init or []
    seq = datasets.open_input(args.input, inits[0] if inits else None, target=args.target, count_frames=False)
    for flag, path in (("--out", args.out), ("--video", args.video)):
        if path:
            writable(flag, Path(path).parent)  # fail before the work, not after it
    # Frames are decoded in a background thread, chunk by chunk, while the tracker runs:
    # memory does not grow with the length of the footage, and no frame is written to disk.
    # The first frame gives the size: the boxes are checked on it before any work, and the
    # chunk (frames whose features are computed together) follows it, so that memory stays
    # bounded on large frames too.
    probe = frames_mod.iter_chunks(seq, 1, prefetch=0, workers=1)  # one decoder: no frames read ahead for nothing
    try:
        height, width = next(probe).shape[1:3]
    finally:
        probe.close()
    boxes = np.stack([np.asarray(b, np.float64) for b in inits]) if len(inits) > 1 else seq.init_box
    for i, b in enumerate(boxes if len(inits) > 1 else [boxes]):
        try:
            check_box(b, height, width)
        except ValueError as exc:
            where = "--init" if inits else args.input
            raise CLIError(f"{where}{f' (target {i + 1})' if len(inits) > 1 else ''}: initial {exc}") from None
    k = len(inits) if len(inits) > 1 else 1
    # Only the annotated video needs the particles (T x N x 5 floats): record them just then.
    config, params = config_params(args, record_particles=bool(args.video), chosen=chosen)
    config = config.replace(chunk=frames_mod.chunk_for(height, width, config.chunk))
    stream = frames_mod.iter_chunks(seq, config.chunk)
    done: list = []  # boxes of every segment tracked, (k, n, 4) each: written even if a later frame fails

    def keep(seg):
        b = np.asarray(seg.info.box, np.float64)
        done.append(b if k > 1 else b[None])

    record = params_record(args, args.mode, params, chosen)

    def save_boxes():
        if args.out and done:
            paths = target_paths(args.out, k)
            for path, b in zip(paths, np.concatenate(done, axis=1)):
                write_boxes(path, b)
            metrics.write_report(params_path(args.out), {"input": str(args.input), **record})
            return paths
        return []

    with contextlib.ExitStack() as stack:
        hooks = [keep]
        if args.video:
            from jaxsal.video import video_writer

            write = stack.enter_context(video_writer(args.video, width, height, fps=25))
            hooks.append(Annotator(write, seq.groundtruth if k == 1 else None))
        try:
            res = run_sequence(jax.random.key(args.seed), config, params, stream, boxes,
                               on_segment=lambda seg: [h(seg) for h in hooks])
        except (datasets.DataError, ValueError) as exc:
            paths = save_boxes()
            saved = f" (boxes of the {sum(d.shape[1] for d in done)} frames before it: {', '.join(map(str, paths))})" if paths else ""
            raise CLIError(f"{exc}{saved}") from None
    n = res.boxes.shape[-2]
    lost = np.asarray(res.info.lost).reshape(k, -1)
    print(f"params: {chosen.describe()}" + (f" (from {chosen.describe_sources()})" if chosen.values else ""))
    print(f"{seq.name}: {n} frames, {k} target(s), mode {args.mode}, N={args.particles}: FPS {res.fps:.0f} "
          f"(compile {res.compile_seconds:.1f}s), lost in {', '.join(str(int(c)) for c in lost.sum(axis=1))} frames")
    if seq.groundtruth is not None and k == 1:
        ev = metrics.evaluate(res.boxes, seq.groundtruth[:n])
        print(f"AUC {ev['auc']:.3f}  P@20 {ev['precision_20']:.3f}")
    paths = save_boxes()
    if paths:
        print(f"boxes: {', '.join(map(str, paths))}; parameters: {params_path(args.out)}")
    if args.video:
        print(f"annotated video: {args.video}")
    return 0


def params_path(out) -> Path:
    """Where ``track --out OUT`` records the parameters: ``OUT.params.json`` beside the boxes
    (``boxes.txt`` -> ``boxes.params.json``; one file for every target)."""
    p = Path(out)
    return p.with_name(f"{p.stem if p.suffix else p.name}.params.json")


COMMANDS = {"demo": cmd_demo, "track": cmd_track}
