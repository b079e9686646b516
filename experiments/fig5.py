"""The paper's Fig. 5 as the paper shows it: colour only, saliency only, both, on a head sequence.

The paper's test video is a 500-frame head sequence with a moving camera,
rotation and changes of shape and size, shown at frames 1, 63, 83, 96, 105,
156, 178 and 244 for (a) colour only, (b) saliency only and (c) ASVM and
saliency. OTB's Girl (500 frames, in ../shared/data/otb) is that kind of
sequence. This script tracks Girl with the paper's three modes (presets
``color``, ``saliency`` and ``paper``, each at its own parameters) and the
project's default (``full``), and draws one row per mode at those frames:
the mode's box (green; red when the tracker flags the frame lost) and the
ground truth (yellow), with each mode's AUC on the sequence.

    python experiments/fig5.py [--seed 0] [--particles 256]

writes experiments/results/fig5.png and fig5.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import cv2
import jax
import numpy as np

from jaxsal import datasets, metrics, presets
from jaxsal.runner import run_sequence
from jaxsal.video import draw_frame

HERE = Path(__file__).resolve().parent
DATA = HERE.parent.parent / "shared" / "data" / "otb"
OUT = HERE / "results"
FRAMES = (1, 63, 83, 96, 105, 156, 178, 244)  # the paper's, 1-based
ROWS = (("color", "(a) colour only"), ("saliency", "(b) saliency only"), ("paper", "(c) ASVM + saliency (the paper)"),
        ("full", "jaxsal default (full)"))
SCALE = 2  # Girl is 128 x 96: draw at twice the size


def _label(img: np.ndarray, text: str) -> np.ndarray:
    bar = np.full((22, img.shape[1], 3), 255, np.uint8)
    cv2.putText(bar, text, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([bar, img], axis=0)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DATA))
    ap.add_argument("--sequence", default="Girl")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--particles", type=int, default=256)
    args = ap.parse_args(argv)

    seq = datasets.load_sequence(Path(args.data) / args.sequence)
    frames = datasets.load_frames(seq)
    picks = [f - 1 for f in FRAMES if f <= seq.num_frames]
    rows, report = [], {}
    for name, title in ROWS:
        config, params = presets.preset(name, n_particles=args.particles)
        res = run_sequence(jax.random.key(args.seed), config, params, frames, seq.init_box)
        ev = metrics.evaluate(res.boxes, seq.groundtruth)
        report[name] = {"title": title, "auc": ev["auc"], "precision_20": ev["precision_20"], "fps": res.fps,
                        "boxes": {str(t + 1): res.boxes[t].tolist() for t in picks}}
        tiles = []
        for t in picks:
            big = cv2.resize(frames[t], None, fx=SCALE, fy=SCALE, interpolation=cv2.INTER_NEAREST)
            box = res.boxes[t] * [SCALE, SCALE, SCALE, SCALE] - [SCALE - 1, SCALE - 1, 0, 0]
            gt = seq.groundtruth[t] * [SCALE, SCALE, SCALE, SCALE] - [SCALE - 1, SCALE - 1, 0, 0]
            tiles.append(draw_frame(big, box, lost=bool(res.info.lost[t]), gt=gt, index=t + 1))
        row = np.concatenate([np.concatenate([tile, np.full((tile.shape[0], 4, 3), 255, np.uint8)], axis=1) for tile in tiles], axis=1)
        rows.append(_label(row, f"{title}: AUC {ev['auc']:.3f}, P@20 {ev['precision_20']:.2f}"))
        print(f"{title:>34}: AUC {ev['auc']:.3f} P@20 {ev['precision_20']:.3f}", flush=True)
    strip = np.concatenate(rows, axis=0)
    OUT.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(OUT / "fig5.png"), cv2.cvtColor(strip, cv2.COLOR_RGB2BGR))
    meta = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "machine": platform.machine(), "cpus": os.cpu_count(),
            "jax": jax.__version__, "sequence": seq.name, "frames": list(FRAMES), "seed": args.seed,
            "particles": args.particles, "modes": report}
    (OUT / "fig5.json").write_text(json.dumps(meta, indent=1))
    print(f"wrote {OUT / 'fig5.png'}")


if __name__ == "__main__":
    main()
