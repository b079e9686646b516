"""jaxsal as a TraX tracker for the VOT toolkit (``vot-trax`` on the package index; ``pip install "jaxsal[trax]"``).

The VOT toolkit (``vot-toolkit``) runs a tracker as a separate process and
talks to it with the TraX protocol (the ``vot-trax`` package: the reference
``libtrax`` and its Python bindings) over the process's stdin/stdout, or a
socket when ``TRAX_SOCKET`` is set; ``trax.Server`` picks the channel from
the environment the client sets. :func:`serve` is that process: ``jaxsal
trax`` on the command line. Its ``trackers.ini`` entry (docs/integrations.md)::

    [jaxsal]
    label = jaxsal
    protocol = trax
    command = jaxsal trax --mode full --particles 256

Per TraX session: the client's ``initialize`` carries the frame (an image
path, channel ``color``) and the region; each ``frame`` request carries the
next image; the reply is the tracked region with a ``confidence`` property.

* Regions: rectangles and polygons in (VOT gives polygons); a polygon is
  replaced by its axis-aligned bounding box (min / max of its points, as the
  VOT toolkit's own ``convert`` does). Replies are rectangles (the VOT
  toolkit scores any region type against its ground truth). Coordinates are
  VOT's: 0-based pixels, which :class:`jaxsal.Tracker` takes (OpenCV's).
* Images: file paths (``Image.PATH``, what the VOT toolkit sends) read with
  OpenCV (BGR) and in-memory images (``Image.MEMORY``, RGB).
* Objects: the server declares itself multi-object: one :class:`jaxsal.Tracker`
  per object of ``initialize``, and an object that a ``frame`` request adds
  starts on that frame (VOTS stacks track several objects; VOT's classic
  stacks send one).
* The tracker compiles once per frame size (its step once per bucket of sizes,
  :func:`jaxsal.kernel.canvas`; a session re-initialised on frames of a size
  seen before compiles nothing); the first ``frame`` of a
  session also initialises (eq. 6's motion needs the next frame), so its
  reply takes longer.
* Nothing but the protocol may go to stdout in stdio mode: :func:`serve`
  sends Python's ``sys.stdout`` to stderr first. A request it cannot serve
  (a mask region, an unreadable image) ends the session with the reason
  (``trax.reason``), which the client reports.
"""

from __future__ import annotations

import sys

import numpy as np

__all__ = ["serve", "region_box", "TRACKER_NAME"]

TRACKER_NAME = "jaxsal"


def region_box(region) -> tuple[float, float, float, float]:
    """A TraX region as ``(x, y, w, h)`` (0-based): a rectangle as it is, a polygon's bounding box.

    Raises:
      ValueError: a mask or special region, or a polygon of zero extent.
    """
    from trax import Region

    kind = region.type
    if kind == Region.RECTANGLE:
        return tuple(float(v) for v in region.bounds())
    if kind == Region.POLYGON:
        pts = np.asarray(list(region), np.float64)
        x0, y0 = pts.min(axis=0)
        x1, y1 = pts.max(axis=0)
        if x1 <= x0 or y1 <= y0:
            raise ValueError(f"polygon of zero extent: {pts.tolist()}")
        return float(x0), float(y0), float(x1 - x0), float(y1 - y0)
    raise ValueError(f"region type {kind!r} is not supported: jaxsal tracks boxes (rectangles and polygons)")


def _image(images) -> tuple[np.ndarray, bool]:
    """The ``color`` image of a request: ``(pixels, is_bgr)``."""
    import cv2
    from trax import FileImage, MemoryImage

    img = images.get("color") if isinstance(images, dict) else None
    if img is None:
        raise ValueError(f"the request has no color image (channels: {sorted(images or {})})")
    if isinstance(img, FileImage):
        path = img.path()
        a = cv2.imread(path, cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)
        if a is None:
            raise ValueError(f"{path}: cannot read the image")
        return a, True
    if isinstance(img, MemoryImage):
        a = np.asarray(img.array())
        if a.ndim == 2 or a.shape[-1] == 1:
            a = np.repeat(a.reshape(a.shape[0], a.shape[1], 1), 3, axis=2)
        return np.ascontiguousarray(a.astype(np.uint8)), False
    raise ValueError(f"{type(img).__name__} is not supported (file paths and memory images are)")


def serve(mode: str = "full", *, seed: int = 0, log: bool | str = False, **overrides) -> int:
    """Serve :class:`jaxsal.Tracker` over TraX until the client quits; returns 0.

    Args:
      mode: a preset of :data:`jaxsal.presets.PRESETS`.
      seed: the tracker's seed (the same boxes for the same frames).
      log: ``libtrax``'s protocol log, as ``trax.Server`` takes it: ``True``
        to the console, a path to that file.
      **overrides: :class:`~jaxsal.config.TrackerConfig` / :class:`~jaxsal.params.TrackerParams`
        fields, checked before the session starts.

    Raises:
      ValueError: bad overrides (before the handshake).
      trax.TraxException: the channel broke.
    """
    from trax import Image, Rectangle, Region, Server, TraxStatus

    from jaxsal.opencv import Tracker

    sys.stdout = sys.stderr  # stdout carries the protocol
    Tracker(mode, seed=seed, **overrides)  # every value checked before the handshake

    def start(frame, bgr, region) -> Tracker:
        t = Tracker(mode, seed=seed, rgb=not bgr, **overrides)  # cheap: the compiled programs are shared
        t.init(frame, region_box(region))
        return t

    trackers: list[Tracker] = []
    reason = None
    server = Server([Region.RECTANGLE, Region.POLYGON], [Image.PATH, Image.MEMORY], ["color"],
                    tracker_name=TRACKER_NAME, tracker_description=f"jaxsal {mode}: saliency + ASVM particle filter",
                    tracker_family="jaxsal", log=log, multiobject=True)
    try:
        while True:
            request = server.wait()
            if request.type in (TraxStatus.QUIT, TraxStatus.ERROR):
                break
            try:
                frame, bgr = _image(request.image)
                if request.type == TraxStatus.INITIALIZE:
                    if not request.objects:
                        raise ValueError("initialize without a region")
                    trackers = [start(frame, bgr, region) for region, _ in request.objects]
                    replies = [(t.box, 1.0) for t in trackers]
                else:
                    if not trackers:
                        raise ValueError("a frame before initialize")
                    replies = []
                    for t in trackers:
                        _, box = t.update(frame)
                        replies.append((box, t.confidence))
                    new = [start(frame, bgr, region) for region, _ in request.objects or []]  # objects added now
                    trackers += new
                    replies += [(t.box, 1.0) for t in new]
            except (ValueError, TypeError, RuntimeError) as exc:
                reason = f"jaxsal: {exc}"
                break
            server.status([(Rectangle.create(*box), {"confidence": f"{conf:.4f}"}) for box, conf in replies])
    finally:
        server.quit(reason=reason)
    return 0
