"""Decoded frames for the tracker: streamed chunk by chunk beside the tracking, and a bounded, opt-in cache.

Conventions (the tracker relies on them):

* A frame is ``(H, W, 3)`` ``uint8`` **RGB**, decoded as :mod:`jaxsal.datasets`
  describes (grayscale replicated, alpha dropped, EXIF orientation ignored).
  A chunk is ``(n, H, W, 3)``: consecutive frames, ``n == chunk`` except the
  last, an array the consumer may keep (the stream never writes to it again).
* :func:`iter_chunks` decodes in a background thread that stays at most
  ``prefetch`` chunks ahead (a bounded queue), so decoding overlaps the
  caller's work, and a stream holds at most ``prefetch + 3`` chunk arrays
  (queued, being filled, the consumer's; reused once the consumer drops them)
  whatever the length of the footage: about 600 MiB peak RSS for 720p video,
  imports included, at 1,500 and at 15,000 frames
  (``experiments/results/bench_stream.md``). Stopping early (``close()``,
  garbage collection, an exception in the consumer) stops and joins the thread.
* Nothing lost: when frame ``k`` cannot be read (corrupt or truncated image, a
  video that ends before ``num_frames``, a frame of another size), the frames
  before it come out first (a short chunk, or none when ``k`` starts a chunk),
  then :class:`~jaxsal.datasets.DataError` with one line naming the frame. A
  caller that tracks every chunk it receives has tracked exactly the frames
  before the bad one. :func:`as_chunks` keeps the same rule for user input.
* Cache policy: nothing is written to disk unless a caller asks (``cache=``).
  An entry is one raw ``.npy`` per sequence in ``cache_root()/frames/``, keyed
  by the resolved paths, mtimes and sizes of the files (an edited frame
  invalidates it), written to a temporary file and renamed into place (atomic:
  another process never sees half a file), and read back with plain reads
  chunk by chunk (not memory-mapped, so reading does not grow the resident
  set). The total stays within :func:`cache_limit` (``$JAXSAL_CACHE_MAX``,
  default 4 GiB; ``0`` turns the cache off, reads included): a new entry first
  evicts the least recently used ones (a read counts as a use) under a lock
  on the folder, and reserves its full size while it is written; an entry
  larger than the limit is not cached. Only frame entries are ever removed,
  never the compilation cache in ``cache_root()/xla``.

Example:
    >>> from jaxsal import datasets, frames
    >>> seq = datasets.load_sequence("../shared/data/otb/Girl")   # doctest: +SKIP
    >>> for chunk in frames.iter_chunks(seq, 32):                  # doctest: +SKIP
    ...     pass                                                   # (<=32, H, W, 3) uint8 RGB
"""

from __future__ import annotations

import contextlib
import datetime
import hashlib
import io
import json
import os
import queue
import re
import sys
import tempfile
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

from jaxsal.datasets import DataError, Sequence, cache_root

try:
    import fcntl
except ImportError:  # not POSIX: no inter-process lock, the after-write eviction still bounds the total
    fcntl = None

__all__ = ["iter_chunks", "as_chunks", "chunk_for", "CHUNK_PIXELS", "decode_image", "default_workers", "cached_frames", "CacheEntry",
           "cache_info", "cache_clear", "cache_limit", "compile_cache_limit", "DEFAULT_CACHE_MAX",
           "DEFAULT_COMPILE_CACHE_MAX"]

DEFAULT_CACHE_MAX = 4 * 2**30
DEFAULT_COMPILE_CACHE_MAX = 2**30
# Pixels of one chunk of frames whose features are computed together: 32 frames of 640x360.
CHUNK_PIXELS = 32 * 640 * 360
_CACHE_VERSION = 2
_ABANDONED_S = 3600.0  # a temporary file unwritten this long belongs to a dead process
_ENTRY_RE = re.compile(r"^(?P<name>.+)-[0-9a-f]{24}\.npy$")
_TMP_RE = re.compile(r"^\..+\.npy\.tmp$")
_SIZE_RE = re.compile(r"^(\d+(?:\.\d*)?|\.\d+)\s*([kmgt]?)(?:i?b)?$", re.I)
_DONE, _CHUNK, _ERROR = range(3)


# ----------------------------------------------------------------- decoding
def decode_image(path: str | os.PathLike) -> np.ndarray:
    """Decodes one image file to ``(H, W, 3)`` uint8 RGB; :class:`DataError` naming the file if it cannot."""
    path = Path(path)
    try:
        data = np.fromfile(path, dtype=np.uint8)
    except OSError as e:
        raise DataError(f"{path}: cannot read ({e.strerror})") from None
    if data.size == 0:
        raise DataError(f"{path}: empty image file")
    raw = data.tobytes()
    # OpenCV decodes a truncated JPEG with only a warning; an intact one has an EOI
    # marker after its last start-of-scan (0xFF is byte-stuffed inside scan data, so
    # FF D9 cannot occur there). Bytes after EOI are allowed.
    if raw[:2] == b"\xff\xd8" and raw.find(b"\xff\xd9", max(raw.rfind(b"\xff\xda"), 0)) < 0:
        raise DataError(f"{path}: truncated JPEG (no end-of-image marker after the last scan)")
    img = cv2.imdecode(data, cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)
    if img is None:
        raise DataError(f"{path}: cannot decode image (corrupt, truncated or unsupported)")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def _image_frames(paths, start: int, workers: int):
    """``(where, name, frame, is_bgr)`` of ``paths[start:]``, decoded by a pool a few frames ahead."""
    todo = iter(range(start, len(paths)))
    pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="jaxsal-decode")
    window: deque = deque()  # a sliding window, not pool.map, which would decode everything at once

    def submit():
        i = next(todo, None)
        if i is not None:
            window.append((paths[i], pool.submit(decode_image, paths[i])))

    try:
        for _ in range(2 * workers):
            submit()
        while window:
            p, fut = window.popleft()
            submit()
            yield str(p), p.name, fut.result(), False
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _video_frames(path: Path, n: int, start: int):
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise DataError(f"{path}: cannot open as a video")
        for i in range(n):
            if i < start:
                ok, bgr = cap.grab(), None  # skipped frames are not converted
            else:
                ok, bgr = cap.read()
            if not ok or (i >= start and bgr is None):
                raise DataError(f"{path}: frame {i + 1} of {n} cannot be decoded")
            if i >= start:
                yield f"{path}: frame {i + 1}", f"frame {i + 1}", bgr, True
    finally:
        cap.release()


class _Arrays:
    """Chunk arrays of one stream, reusing an array only once nothing but this list refers to it.

    A fresh 1280x720 chunk costs about 1.3 ms a frame in page faults. An array
    that no one else references cannot be seen by anyone, so writing into it
    again is safe (NumPy views, buffer exports and JAX's zero-copy host arrays
    all hold a reference). Needs CPython's reference counts (with the GIL).
    """

    _REUSE = sys.implementation.name == "cpython" and getattr(sys, "_is_gil_enabled", lambda: True)()

    def __init__(self, keep: int):
        self.arrays: list[np.ndarray] = []
        self.keep = keep

    def empty(self, shape: tuple[int, ...]) -> np.ndarray:
        for i in range(len(self.arrays) if self._REUSE else 0):
            a = self.arrays[i]
            if a.shape == shape and sys.getrefcount(a) == 3:  # the list, ``a`` and the call's argument
                del self.arrays[i]
                self.arrays.append(a)
                return a
            del a
        a = np.empty(shape, np.uint8)
        self.arrays.append(a)
        del self.arrays[:-self.keep]
        return a


def _decoded_chunks(seq: Sequence, chunk: int, start: int, workers: int,
                    arrays: _Arrays) -> Iterator[np.ndarray]:
    """Decodes ``seq`` from frame ``start`` into chunks, checking every frame against the first."""
    src = (_video_frames(seq.video_path, seq.num_frames, start) if seq.video_path is not None
           else _image_frames(seq.frame_paths, start, workers))
    buf, fill, left, first = None, 0, seq.num_frames - start, None
    try:
        for where, name, img, bgr in src:
            if first is None:
                first = (name, img.shape)
            elif img.shape != first[1]:
                raise DataError(f"{where}: frame is {img.shape[1]}x{img.shape[0]}, {first[0]} is "
                                f"{first[1][1]}x{first[1][0]} (mixed frame sizes)")
            if buf is None:
                buf, fill = arrays.empty((min(chunk, left), *img.shape)), 0
            if bgr:
                cv2.cvtColor(img, cv2.COLOR_BGR2RGB, dst=buf[fill])
            else:
                buf[fill] = img
            fill += 1
            if fill == len(buf):
                left -= fill
                out, buf = buf, None
                yield out
                del out  # so that the array can be reused once the consumer drops it
    except Exception:
        if buf is not None and fill:
            yield buf[:fill]  # nothing lost: the good frames before the bad one
        raise
    finally:
        src.close()


# ----------------------------------------------------------------- streaming
def chunk_for(height: int, width: int, max_chunk: int = 32) -> int:
    """Frames per chunk for ``height x width`` frames: as many as fit :data:`CHUNK_PIXELS`, 1 to ``max_chunk``.

    A chunk's features (full-resolution colour bins and intensity, and the
    compiled program's temporaries) take about 11 bytes per pixel of every frame
    in it, and a stream holds a few chunks of frames: 340 MiB of temporaries for
    32 frames of 1280x720. Tracking results do not depend on the chunk (every
    frame has its own key), and on 1280x720 frames chunks of 8 ran as fast as
    chunks of 32 (experiments/results/bench_stream.md).

    Example:
        >>> from jaxsal.frames import chunk_for
        >>> chunk_for(360, 640), chunk_for(720, 1280), chunk_for(2160, 3840)
        (32, 8, 1)
    """
    if height < 1 or width < 1 or max_chunk < 1:
        raise ValueError(f"chunk_for needs a positive frame size and max_chunk, got {height}x{width}, {max_chunk}")
    return max(1, min(int(max_chunk), CHUNK_PIXELS // (int(height) * int(width))))


def default_workers() -> int:
    """Image-decoding threads of a stream: ``min(8, cpus - 1)``, at least 1.

    One core is left to the tracker that consumes the stream. (On 2 loaded
    cores, 1 and 2 workers decoded 720p JPEG within the run-to-run noise:
    ``experiments/results/bench_stream.md``.)
    """
    return max(1, min(8, (os.cpu_count() or 2) - 1))


def iter_chunks(seq: Sequence, chunk: int, *, prefetch: int = 2, start: int = 0,
                cache: bool | str | os.PathLike | None = None,
                workers: int | None = None) -> Iterator[np.ndarray]:
    """Yields the frames ``start .. T-1`` of a sequence, ``chunk`` at a time, decoded ahead in a thread.

    Args:
        seq: A :class:`~jaxsal.datasets.Sequence` (image folder, benchmark
            sequence or video); its ``num_frames`` frames are read.
        chunk: Frames per chunk (the tracker's ``config.chunk``).
        prefetch: Chunks decoded ahead in a background thread (a bounded queue);
            ``0`` decodes in the caller's thread, when it asks.
        start: First frame (0-based).
        cache: ``None`` / ``False``: no disk cache. ``True``: the bounded cache
            under :func:`~jaxsal.datasets.cache_root`; a path: the same under
            that root. A hit is read instead of decoding; a miss is written
            while it streams (only when ``start == 0`` and the whole sequence
            is read; abandoned otherwise).
        workers: Threads decoding image files (default :func:`default_workers`).

    Yields:
        ``(n, H, W, 3)`` uint8 RGB chunks, ``n == chunk`` except the last.

    Raises:
        DataError: after the chunk of the good frames before it, for the first
            frame that cannot be decoded, is cut short, or differs in size from
            the first frame read; any error of the decoder thread is re-raised
            here. ``ValueError`` for a bad ``chunk``/``prefetch``/``start``.

    Example:
        >>> from jaxsal import datasets, frames
        >>> seq = datasets.video_file("clip.mp4", "10,20,40,30")    # doctest: +SKIP
        >>> [len(c) for c in frames.iter_chunks(seq, 32)]          # doctest: +SKIP
        [32, 32, 7]
    """
    if chunk <= 0:
        raise ValueError(f"chunk must be positive, got {chunk}")
    if prefetch < 0:
        raise ValueError(f"prefetch must be >= 0, got {prefetch}")
    if seq.num_frames <= 0 or (seq.frame_paths is None and seq.video_path is None):
        raise DataError(f"{seq.name}: sequence has no frames")
    if not 0 <= start <= seq.num_frames:
        raise ValueError(f"start must be in 0..{seq.num_frames}, got {start}")
    root = None if cache is None or cache is False else cache_root(None if cache is True else cache)
    workers = workers or default_workers()

    def source() -> Iterator[np.ndarray]:
        return _sequence_chunks(seq, chunk, start, root, workers, prefetch)

    return source() if prefetch == 0 else _background(source, prefetch)


def _lower_priority() -> None:
    """Lowers the calling thread's scheduling priority to the lowest (Linux: ``nice`` 19 for this
    thread and the threads it starts, i.e. the decoding pool and FFmpeg's).

    A stream's decoder is meant to fill the cores' idle time beside the tracker, not to take
    time from it: at equal priority, decoding 720p video beside the 2-core tracker slowed the
    tracker by ~19 % (43 -> 35 FPS), and the queue never ran dry either way. Where the
    platform has no per-thread priority, nothing changes."""
    if sys.platform.startswith("linux") and hasattr(os, "setpriority"):
        try:
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 19)
        except OSError:  # not permitted (seccomp): decode at the caller's priority
            pass


def _background(make_source: Callable[[], Iterator[np.ndarray]], prefetch: int) -> Iterator[np.ndarray]:
    """Runs ``make_source()`` in a thread at most ``prefetch`` items ahead; the thread starts on the first ``next``."""
    q: queue.Queue = queue.Queue(maxsize=prefetch)
    stop = threading.Event()

    def put(item) -> bool:
        while not stop.is_set():
            try:
                q.put(item, timeout=0.05)
                return True
            except queue.Full:
                pass
        return False

    def run():
        src = None
        try:
            _lower_priority()
            src = make_source()
            for c in src:
                if not put((_CHUNK, c)):
                    return
            put((_DONE, None))
        except BaseException as e:  # noqa: BLE001 - handed to the consumer, raised there
            put((_ERROR, e))
        finally:
            if src is not None:
                src.close()

    thread = threading.Thread(target=run, name="jaxsal-frames", daemon=True)
    thread.start()
    try:
        while True:
            kind, item = q.get()
            if kind == _CHUNK:
                yield item
            elif kind == _ERROR:
                raise item
            else:
                return
    finally:
        stop.set()
        if thread is not threading.current_thread():  # a collector may run this anywhere
            thread.join()


def _sequence_chunks(seq: Sequence, chunk: int, start: int, root: Path | None, workers: int,
                     prefetch: int):
    arrays = _Arrays(keep=prefetch + 3)  # queued, blocked in put or being filled, the consumer's
    limit = cache_limit() if root is not None else 0
    if limit > 0:
        try:
            target = _entry_path(root, seq)
        except DataError:  # a missing frame: stream without the cache, the error comes at that frame
            target = None
        hit = _open_entry(target, seq.num_frames) if target is not None else None
        if hit is not None:
            yield from _read_entry(*hit, chunk, start, arrays)
            return
        if target is not None and start == 0:
            writer = _CacheWriter(root, target, seq.num_frames, limit)
            src = _decoded_chunks(seq, chunk, start, workers, arrays)
            try:
                for c in src:
                    writer.write(c)  # before the consumer sees it (it may write to its chunk)
                    yield c
                writer.commit()
            finally:
                writer.abort()  # no-op after a commit
                src.close()
            return
    yield from _decoded_chunks(seq, chunk, start, workers, arrays)


# ----------------------------------------------------------------- user input
def as_chunks(frames, chunk: int) -> Iterator[np.ndarray]:
    """Re-chunks what a user gives into chunks of exactly ``chunk`` frames (the last shorter).

    Args:
        frames: A ``(T, H, W, 3)`` array (NumPy or JAX; chunks are views, no
            copy); an iterable / iterator of frames ``(H, W, 3)`` or of chunks
            ``(n, H, W, 3)`` of any, mixed lengths (a camera loop, a decoder);
            or a :class:`~jaxsal.datasets.Sequence` (then :func:`iter_chunks`).
            ``uint8``, or float in ``[0, 1]``; every item of the first item's
            dtype and size. An iterator with ``close()`` is closed when this
            generator ends or is closed. An item that already spans whole
            chunks is passed on as views: an iterator that reuses one buffer
            must yield copies of it.
        chunk: Frames per output chunk.

    Yields:
        ``(chunk, H, W, 3)`` arrays of the input's dtype; the last may be shorter.

    Raises:
        ValueError / TypeError naming the item (0-based position in
        ``frames``) and the frame (1-based) for a bad shape, dtype, size or
        value range, after the good frames before it have come out; an error
        raised by the iterator itself also comes after the frames before it.

    Example:
        >>> import numpy as np
        >>> from jaxsal.frames import as_chunks
        >>> [c.shape[0] for c in as_chunks([np.zeros((5, 4, 6, 3), np.uint8), np.zeros((4, 6, 3), np.uint8)], 4)]
        [4, 2]
    """
    if chunk <= 0:
        raise ValueError(f"chunk must be positive, got {chunk}")
    if isinstance(frames, Sequence):
        return iter_chunks(frames, chunk)
    if hasattr(frames, "shape") and hasattr(frames, "dtype"):
        shape = tuple(frames.shape)
        if len(shape) != 4 or shape[-1] != 3:
            raise ValueError(f"frames: expected a (T, H, W, 3) array, got shape {shape}")
        _check_dtype(frames.dtype, "frames")
        return _array_chunks(frames, chunk)
    if isinstance(frames, (str, bytes)) or not isinstance(frames, Iterable):
        raise TypeError(f"frames must be an array, an iterable of frames or chunks, or a Sequence; "
                        f"got {type(frames).__name__}")
    return _rechunk(frames, chunk)


def _check_dtype(dtype, what: str) -> None:
    dtype = np.dtype(dtype)
    if dtype != np.uint8 and not np.issubdtype(dtype, np.floating):
        raise TypeError(f"{what}: dtype {dtype}, expected uint8 or float in [0, 1]")


def _bad_range(x) -> tuple[int, float, float] | None:
    """``(index, min, max)`` of the first float frame of ``x`` with values outside [0, 1] (or NaN)."""
    if x.dtype == np.uint8 or len(x) == 0:
        return None
    flat = x.reshape(len(x), -1)
    lo, hi = np.asarray(flat.min(axis=1)), np.asarray(flat.max(axis=1))
    bad = np.flatnonzero(~((lo >= 0) & (hi <= 1)))  # NaN fails both comparisons
    return None if bad.size == 0 else (int(bad[0]), float(lo[bad[0]]), float(hi[bad[0]]))


def _range_error(where: str, bad) -> ValueError:
    return ValueError(f"{where}: values outside [0, 1] (min {bad[1]:g}, max {bad[2]:g}); "
                      "float frames must be in [0, 1]")


def _array_chunks(frames, chunk: int) -> Iterator[np.ndarray]:
    for s in range(0, frames.shape[0], chunk):
        view = frames[s:s + chunk]
        if (bad := _bad_range(view)) is not None:
            if bad[0]:
                yield view[:bad[0]]
            raise _range_error(f"frames: frame {s + bad[0] + 1}", bad)
        yield view


def _rechunk(frames: Iterable, chunk: int) -> Iterator[np.ndarray]:
    it = iter(frames)
    buf, fill, seen, ref = None, 0, 0, None  # ref: (H, W, dtype) of the first item

    def take(x):  # appends x to the buffer; yields every full chunk
        nonlocal buf, fill
        k = 0
        while k < len(x):
            if buf is None and len(x) - k >= chunk:
                yield x[k:k + chunk]  # whole chunks pass through as views
                k += chunk
                continue
            if buf is None:
                buf, fill = np.empty((chunk, *x.shape[1:]), x.dtype), 0
            m = min(chunk - fill, len(x) - k)
            buf[fill:fill + m] = x[k:k + m]
            fill, k = fill + m, k + m
            if fill == chunk:
                out, buf = buf, None
                yield out

    try:
        for i, item in enumerate(it):
            where = f"frames item {i}"
            try:
                x = np.asarray(item)
            except (TypeError, ValueError) as e:
                raise TypeError(f"{where}: not an array ({e})") from None
            if x.ndim == 3:
                x = x[None]
            if x.ndim != 4:
                raise ValueError(f"{where}: expected a frame (H, W, 3) or a chunk (n, H, W, 3), got shape {x.shape}")
            if x.shape[-1] != 3:
                raise ValueError(f"{where}: {x.shape[-1]} channels, expected 3 (RGB)")
            _check_dtype(x.dtype, where)
            if ref is None:
                ref = (x.shape[1], x.shape[2], x.dtype)
            if x.dtype != ref[2]:
                raise TypeError(f"{where}: dtype {x.dtype}, the first item's is {ref[2]}")
            if x.shape[1:3] != ref[:2]:
                raise ValueError(f"{where} (frame {seen + 1}): frame is {x.shape[2]}x{x.shape[1]}, "
                                 f"frame 1 is {ref[1]}x{ref[0]} (mixed frame sizes)")
            bad = _bad_range(x)
            good = x if bad is None else x[:bad[0]]
            yield from take(good)
            seen += len(good)
            if bad is not None:
                raise _range_error(f"{where} (frame {seen + 1})", bad)
    except Exception:
        if buf is not None and fill:
            yield buf[:fill]  # nothing lost: the good frames before the bad item
        raise
    finally:
        if hasattr(it, "close"):
            it.close()
    if buf is not None and fill:
        yield buf[:fill]


# ----------------------------------------------------------------- the cache
class CacheEntry(NamedTuple):
    """One cached sequence (:func:`cache_info`)."""

    name: str               #: sequence name (file name without the key)
    path: Path              #: the ``.npy`` file
    bytes: int              #: file size
    last_used: float        #: POSIX time of the last read or write
    frames: int             #: ``T`` (0 if the header is unreadable)
    shape: tuple[int, ...]  #: ``(H, W, 3)`` (``()`` if unreadable)


def cache_limit() -> int:
    """The cache's size limit in bytes: ``$JAXSAL_CACHE_MAX`` or 4 GiB.

    ``$JAXSAL_CACHE_MAX`` is plain bytes or a number with ``K``, ``M``, ``G``
    or ``T`` (powers of 1024; ``2G``, ``500M``, ``1.5GiB``); ``0`` turns the
    cache off. :class:`DataError` for anything else.
    """
    return _env_size("JAXSAL_CACHE_MAX", DEFAULT_CACHE_MAX)


def compile_cache_limit() -> int:
    """The size limit in bytes of the compiled programs the command line keeps in ``cache_root()/xla``
    (JAX's persistent compilation cache, least recently used programs evicted by JAX):
    ``$JAXSAL_JAX_CACHE_MAX`` (read as :func:`cache_limit` reads its variable) or 1 GiB; ``0``: none kept."""
    return _env_size("JAXSAL_JAX_CACHE_MAX", DEFAULT_COMPILE_CACHE_MAX)


def _env_size(name: str, default: int) -> int:
    raw = os.environ.get(name, "").strip()
    if not raw:
        return default
    m = _SIZE_RE.match(raw)
    if m is None:
        raise DataError(f"{name}: cannot read {raw!r} as a size (bytes, or e.g. 4G, 500M; 0 = no cache)")
    return int(float(m.group(1)) * 1024 ** " kmgt".index(m.group(2).lower() or " "))


def _frames_dir(root: Path) -> Path:
    return root / "frames"


def _entry_path(root: Path, seq: Sequence) -> Path:
    h = hashlib.sha256()
    files = [seq.video_path] if seq.video_path is not None else list(seq.frame_paths or ())
    meta = [_CACHE_VERSION, seq.num_frames]
    for p in files:
        try:
            st = p.stat()
        except OSError:
            raise DataError(f"{p}: file not found") from None
        meta.append([str(p.resolve()), st.st_mtime_ns, st.st_size])
    h.update(json.dumps(meta).encode())
    safe = re.sub(r"[^A-Za-z0-9._-]", "_", seq.name)
    return _frames_dir(root) / f"{safe}-{h.hexdigest()[:24]}.npy"


def _read_header(f) -> tuple[tuple[int, ...], int] | None:
    """``(shape, data offset)`` of a C-order uint8 ``.npy``, or ``None``."""
    try:
        version = np.lib.format.read_magic(f)
        read = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}
        shape, fortran, dtype = read[version](f)
    except (ValueError, KeyError, OSError, SyntaxError):
        return None
    return (tuple(shape), f.tell()) if dtype == np.uint8 and not fortran else None


def _open_entry(path: Path, num_frames: int):
    """``(file, offset, shape)`` of a complete entry for ``num_frames`` frames (touched), or ``None``."""
    try:
        f = open(path, "rb")  # noqa: SIM115 - handed to _read_entry, which closes it
    except OSError:
        return None
    head = _read_header(f)
    size = os.fstat(f.fileno()).st_size
    if (head is None or len(head[0]) != 4 or head[0][0] != num_frames or head[0][3] != 3
            or size != head[1] + int(np.prod(head[0]))):
        f.close()
        path.unlink(missing_ok=True)  # damaged: rebuilt by this read
        return None
    with contextlib.suppress(OSError):
        os.utime(path)  # least recently used = oldest mtime
    return f, head[1], head[0]


def _read_entry(f, offset: int, shape: tuple[int, ...], chunk: int, start: int,
                arrays: _Arrays) -> Iterator[np.ndarray]:
    frame = int(np.prod(shape[1:]))
    with f:
        f.seek(offset + start * frame)
        for s in range(start, shape[0], chunk):
            buf = arrays.empty((min(chunk, shape[0] - s), *shape[1:]))
            with memoryview(buf.reshape(-1)) as view:
                got = 0
                while got < view.nbytes and (k := f.readinto(view[got:])):
                    got += k
            if got < buf.nbytes:
                raise DataError(f"{f.name}: cache entry cut short at frame {s + got // frame + 1}")
            yield buf
            del buf


@contextlib.contextmanager
def _locked(root: Path):
    """Serialises eviction and reservation between processes sharing the cache (a lock on the folder)."""
    folder = _frames_dir(root)
    folder.mkdir(parents=True, exist_ok=True)
    if fcntl is None:
        yield
        return
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def _entry_files(root: Path) -> list[Path]:
    """Frame entries: ``frames/*.npy`` and the flat ``<name>-<key>.npy`` of the first cache format."""
    out = []
    for folder in (_frames_dir(root), root):
        if folder.is_dir():
            out += [p for p in folder.iterdir() if _ENTRY_RE.match(p.name) and p.is_file()]
    return out


def _stat(p: Path):
    try:
        return p.stat()
    except OSError:
        return None  # removed meanwhile by another process


def _tmp_files(root: Path) -> list[Path]:
    folder = _frames_dir(root)
    return [p for p in folder.iterdir() if _TMP_RE.match(p.name)] if folder.is_dir() else []


def _make_room(root: Path, need: int, limit: int, keep: Path | None = None) -> bool:
    """Evicts least recently used entries until ``need`` more bytes fit in ``limit``; whether they fit."""
    used, now = 0, time.time()
    for t in _tmp_files(root):
        if (st := _stat(t)) is None:
            continue
        if now - st.st_mtime > _ABANDONED_S:
            t.unlink(missing_ok=True)
        else:
            used += st.st_size  # a write in progress has reserved its full size
    entries = sorted(((st, p) for p in _entry_files(root) if (st := _stat(p)) is not None),
                     key=lambda e: e[0].st_mtime)
    used += sum(st.st_size for st, _ in entries)
    for st, p in entries:  # oldest first
        if used + need <= limit:
            break
        if p != keep:
            p.unlink(missing_ok=True)
            used -= st.st_size
    return used + need <= limit


class _CacheWriter:
    """Writes one entry while its chunks stream past: reserve room, append, rename; or nothing at all."""

    def __init__(self, root: Path, target: Path, n_frames: int, limit: int):
        self.root, self.target, self.n, self.limit = root, target, n_frames, limit
        self.file, self.tmp, self.written, self.off = None, None, 0, False

    def write(self, c: np.ndarray) -> None:
        if self.off:
            return
        try:
            if self.file is None:
                self._open(c.shape[1:])
            if self.file is not None:
                self.file.write(memoryview(np.ascontiguousarray(c).reshape(-1)))
                self.written += len(c)
        except OSError:  # a full disk must not stop the tracking
            self.abort()

    def _open(self, frame_shape: tuple[int, ...]) -> None:
        head = io.BytesIO()
        np.lib.format.write_array_header_1_0(
            head, {"descr": "|u1", "fortran_order": False, "shape": (self.n, *frame_shape)})
        size = head.tell() + self.n * int(np.prod(frame_shape))
        if size > self.limit:
            self.off = True
            return
        with _locked(self.root):
            if not _make_room(self.root, size, self.limit):
                self.off = True
                return
            fd, tmp = tempfile.mkstemp(prefix=f".{self.target.stem}-", suffix=".npy.tmp",
                                       dir=self.target.parent)
            self.file, self.tmp = os.fdopen(fd, "wb"), Path(tmp)
            self.file.truncate(size)  # reserves the size in other processes' accounting
        self.file.write(head.getvalue())

    def commit(self) -> None:
        if self.file is None or self.written != self.n:
            return self.abort()
        try:
            self.file.close()
            self.file = None
            with _locked(self.root):
                os.replace(self.tmp, self.target)
                self.tmp = None
                _make_room(self.root, 0, self.limit, keep=self.target)  # concurrent writers
        except OSError:
            self.abort()

    def abort(self) -> None:
        self.off = True
        if self.file is not None:
            self.file.close()
            self.file = None
        if self.tmp is not None:
            self.tmp.unlink(missing_ok=True)
            self.tmp = None


def cached_frames(seq: Sequence, *, cache_dir: str | os.PathLike | None = None) -> np.ndarray | None:
    """The cached ``(T, H, W, 3)`` frames of ``seq``, memory-mapped read-only (and touched).

    ``None`` on a miss or when the cache is off (``$JAXSAL_CACHE_MAX=0``).
    """
    if cache_limit() == 0:
        return None
    try:
        target = _entry_path(cache_root(cache_dir), seq)
    except DataError:
        return None
    hit = _open_entry(target, seq.num_frames)
    if hit is None:
        return None
    f, offset, shape = hit
    with f:
        return np.memmap(f, dtype=np.uint8, mode="r", offset=offset, shape=shape)


def cache_info(cache_dir: str | os.PathLike | None = None) -> list[CacheEntry]:
    """The frame cache's entries, most recently used first (``cache_dir``: the cache root)."""
    out = []
    for p in _entry_files(cache_root(cache_dir)):
        if (st := _stat(p)) is None:
            continue
        head = None
        with contextlib.suppress(OSError), open(p, "rb") as f:
            head = _read_header(f)
        shape = head[0] if head is not None and len(head[0]) == 4 else (0,)
        out.append(CacheEntry(_ENTRY_RE.match(p.name)["name"], p, st.st_size, st.st_mtime,
                              shape[0], tuple(shape[1:])))
    return sorted(out, key=lambda e: -e.last_used)


def cache_clear(cache_dir: str | os.PathLike | None = None, *,
                older_than: float | datetime.timedelta | None = None) -> int:
    """Removes frame entries: all, or those unused for ``older_than`` (seconds or a timedelta).

    Also removes abandoned temporary files (unwritten for an hour, or for
    ``older_than`` if longer); writes in progress and ``cache_root()/xla`` are
    left alone. Returns the bytes freed.
    """
    root = cache_root(cache_dir)
    if isinstance(older_than, datetime.timedelta):
        older_than = older_than.total_seconds()
    now, freed = time.time(), 0
    if not _frames_dir(root).is_dir() and not _entry_files(root):
        return 0
    with _locked(root):
        doomed = [(p, now - older_than if older_than is not None else None) for p in _entry_files(root)]
        doomed += [(t, now - max(_ABANDONED_S, older_than or 0.0)) for t in _tmp_files(root)]
        for p, cutoff in doomed:
            if (st := _stat(p)) is not None and (cutoff is None or st.st_mtime < cutoff):
                p.unlink(missing_ok=True)
                freed += st.st_size
    return freed
