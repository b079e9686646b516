"""Annotated output video: the box, its confidence, a ``LOST`` marker, the particles and a saliency inset.

Written with OpenCV's ``VideoWriter`` (MPEG-4 ``mp4v`` in an ``.mp4``, which
ordinary players open; ``.avi`` gets MJPG). Frames are RGB in, converted to
BGR for OpenCV.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

import cv2
import numpy as np

from jaxsal.io import atomic_output

__all__ = ["draw_frame", "video_writer", "write_video"]

_GREEN = (40, 220, 60)
_RED = (230, 40, 40)
_GT = (250, 220, 40)
_PARTICLE = (90, 160, 255)
_TARGETS = ((255, 140, 0), (200, 60, 255), (0, 200, 200), (255, 255, 255))


def _rect(img, box, color, thickness=2):
    x, y, w, h = (float(v) for v in box)
    if not np.all(np.isfinite([x, y, w, h])):
        return
    p0 = (int(round(x - 1)), int(round(y - 1)))
    p1 = (int(round(x - 1 + w)), int(round(y - 1 + h)))
    cv2.rectangle(img, p0, p1, color, thickness, lineType=cv2.LINE_AA)


def draw_frame(
    frame: np.ndarray,
    box,
    *,
    confidence: float | None = None,
    lost: bool = False,
    gt=None,
    saliency: np.ndarray | None = None,
    particles: np.ndarray | None = None,
    particle_weights: np.ndarray | None = None,
    index: int | None = None,
    others: Iterable | None = None,
) -> np.ndarray:
    """Draw one annotated frame (RGB uint8 in and out).

    Args:
      frame: ``(H, W, 3)`` uint8 RGB.
      box: OTB ``(x, y, w, h)`` estimate (1-based).
      confidence: shown as text; ``lost`` turns the box red and adds ``LOST``.
      gt: optional ground-truth box (drawn thin, yellow).
      saliency: optional ``(h, w)`` map in ``[0, 1]``, drawn as an inset top-right.
      particles: optional ``(N, 2)`` particle centres ``(cx, cy)`` (0-based; the
        first two columns of ``(N, 4)`` boxes ``(cx, cy, w, h)`` are used), drawn as dots.
      particle_weights: optional ``(N,)`` weights: a dot's radius grows from 1
        to 3 pixels with its weight relative to the heaviest, and heavier dots
        are drawn on top.
      index: frame number to print.
      others: optional further targets' boxes ``(x, y, w, h)`` (or ``(box, lost)``
        pairs), drawn in their own colours and numbered from 2.
    """
    img = np.ascontiguousarray(frame.copy())
    height, width = img.shape[:2]
    if particles is not None:
        centres = np.asarray(particles, np.float64)[:, :2]
        radii = np.ones(len(centres), int)
        if particle_weights is not None:
            w = np.nan_to_num(np.asarray(particle_weights, np.float64), nan=0.0)
            order = np.argsort(w, kind="stable")
            centres, w = centres[order], w[order]
            if w.size and w[-1] > 0:
                radii = 1 + np.rint(2 * np.clip(w / w[-1], 0, 1)).astype(int)
        for (cx, cy), r in zip(centres, radii):
            if np.isfinite(cx) and np.isfinite(cy):
                cv2.circle(img, (int(cx), int(cy)), int(r), _PARTICLE, -1)
    if gt is not None:
        _rect(img, gt, _GT, 1)
    color = _RED if lost else _GREEN
    _rect(img, box, color, 2)
    for k, other in enumerate(others or (), start=2):
        obox, olost = other if len(other) == 2 else (other, False)
        ocol = _RED if olost else _TARGETS[(k - 2) % len(_TARGETS)]
        _rect(img, obox, ocol, 2)
        x, y = (float(v) for v in np.asarray(obox, np.float64)[:2])
        if np.isfinite(x) and np.isfinite(y):
            cv2.putText(img, str(k), (int(x), max(10, int(y) - 3)), cv2.FONT_HERSHEY_SIMPLEX, 0.4, ocol, 1, cv2.LINE_AA)
    scale = max(0.35, min(height, width) / 600)
    text = []
    if index is not None:
        text.append(f"#{index}")
    if confidence is not None and np.isfinite(confidence):
        text.append(f"conf {confidence:.2f}")
    if lost:
        text.append("LOST")
    if text:
        cv2.putText(img, "  ".join(text), (4, int(18 * scale + 6)), cv2.FONT_HERSHEY_SIMPLEX, scale, color, 1, cv2.LINE_AA)
    if saliency is not None:
        s = np.clip(np.asarray(saliency, np.float32), 0, 1)
        iw = max(8, width // 4)
        ih = max(4, int(round(iw * s.shape[0] / max(s.shape[1], 1))))
        ih = min(ih, height)
        inset = cv2.applyColorMap((cv2.resize(s, (iw, ih)) * 255).astype(np.uint8), cv2.COLORMAP_INFERNO)[..., ::-1]
        img[:ih, width - iw :] = inset
        cv2.rectangle(img, (width - iw, 0), (width - 1, ih - 1), (255, 255, 255), 1)
    return img


@contextlib.contextmanager
def video_writer(path: str | os.PathLike, width: int, height: int, *, fps: float = 25.0) -> Iterator[Callable[[np.ndarray], None]]:
    """A ``write(frame)`` function for RGB uint8 frames of ``width x height``; the file
    appears at ``path`` (atomically) when the block ends without an exception.

    Frames are written as they come, so a video of any length needs memory for
    one frame only. ``.avi`` gets MJPG, anything else MPEG-4 ``mp4v``.

    Raises:
      OSError: when OpenCV cannot open a writer for the file.
    """
    path = Path(path)
    fourcc = cv2.VideoWriter_fourcc(*("MJPG" if path.suffix.lower() == ".avi" else "mp4v"))
    with atomic_output(path, suffix=path.suffix or ".mp4") as tmp:
        writer = cv2.VideoWriter(str(tmp), fourcc, float(fps), (int(width), int(height)))
        if not writer.isOpened():
            raise OSError(f"{path}: OpenCV cannot write this video format")
        try:
            yield lambda f: writer.write(np.ascontiguousarray(np.asarray(f)[..., ::-1]))
        finally:
            writer.release()


def write_video(path: str | os.PathLike, frames: Iterable[np.ndarray], *, fps: float = 25.0) -> Path:
    """Write RGB uint8 frames (any iterable, consumed one at a time) to ``path`` atomically.

    Raises:
      ValueError: no frames. OSError: when OpenCV cannot open a writer for the file.
    """
    it = iter(frames)
    first = next(it, None)
    if first is None:
        raise ValueError("write_video: no frames")
    height, width = np.shape(first)[:2]
    with video_writer(path, width, height, fps=fps) as write:
        write(first)
        for f in it:
            write(f)
    return Path(path)
