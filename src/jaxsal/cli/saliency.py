"""``jaxsal saliency``: the colour, intensity, motion and fused saliency maps of eqs. 6-9 as images."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxsal.cli.common import CLIError, positive_int

__all__ = ["add_parsers", "COMMANDS"]


def add_parsers(sub) -> None:
    s = sub.add_parser("saliency", help="write the colour, intensity, motion and fused saliency maps (eqs. 6-9)")
    s.add_argument("input", nargs="?", help="image, video, or frame folder (default: a built-in synthetic clip)")
    s.add_argument("--out", default="jaxsal-saliency", help="output folder (default ./jaxsal-saliency)")
    s.add_argument("--frames", type=positive_int("--frames"), default=8, help="frames to process from a clip (default 8)")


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


COMMANDS = {"saliency": cmd_saliency}
