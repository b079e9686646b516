"""Tracking data: benchmark folders as they ship, image folders and video files.

Layouts recognised by :func:`load_sequence` (one sequence folder) and
:func:`list_sequences` (a dataset root):

* **OTB** (OTB-2013/100): ``<seq>/img/*.jpg`` and ``groundtruth_rect.txt``
  (several targets: ``groundtruth_rect.1.txt`` ...); an ``attributes.tsv``.
* **VOT 2013-2015**: frames directly in ``<seq>/`` beside ``groundtruth.txt``
  (8-value polygons or 4-value rectangles).
* **VOT 2016 and later**: frames in ``<seq>/color/`` (or where the ``sequence``
  metadata file's ``channels.color=`` points), ``groundtruth.txt``, a
  ``sequence`` file and per-frame ``*.tag`` files (exposed as
  :attr:`Sequence.flags`). VOT 2020+ segmentation masks (lines starting with
  ``m``) are refused with a :class:`DataError` (jaxsal tracks boxes). A root
  ``list.txt`` names the sequences.
* **GOT-10k** (``train`` / ``val`` / ``test`` folders): ``list.txt`` at the
  root, ``<seq>/00000001.jpg ...`` beside ``groundtruth.txt``, per-frame
  ``absence.label``, ``cover.label``, ``cut_by_image.label``. Frames whose
  target is not visible (``cover == 0``, or ``absence == 1`` without a
  ``cover.label``) are the frames the GOT-10k toolkit leaves out of its
  scores (``experiments/got10k.py``: ``ious[covers > 0]``); here their ground
  truth rows are NaN, and :mod:`jaxsal.metrics` scores NaN rows by OTB's rule
  (docs/integrations.md compares the two). The test split's ground truth has
  frame 1 only: such a sequence has ``groundtruth=None`` and every frame.
* **LaSOT**: ``<root>/<class>/<class>-<n>/img/`` with ``groundtruth.txt``,
  ``full_occlusion.txt`` and ``out_of_view.txt`` (one comma-separated line of
  0/1 per frame). LaSOT's toolkit (``utils/calc_seq_err_robust.m``) removes
  absent frames (fully occluded or out of view) from the counts but keeps
  them in the denominator, i.e. scores them as failures; here their rows are
  NaN, which gives the same success curve and AUC under OTB's rule (the
  precision curve differs: OTB's rule counts an invalid frame as a success).
  Both flags are in :attr:`Sequence.flags`.
* **UAV123** as distributed: ``<root>/data_seq/UAV123/<folder>/000001.jpg``
  with ``<root>/anno/UAV123/<seq>.txt`` (and ``anno/UAV20L``; point at
  ``<root>/anno/UAV20L`` for that set). Split sequences (``bird1_2`` ...) take
  their frame ranges from the UAV123 toolkit's ``configSeqs.m``
  (:data:`UAV123_SPLITS`). NaN rows (the target out of view) are kept.

Conventions (fixed; the tracker relies on them):

* Frames are NumPy ``uint8`` arrays of shape ``(H, W, 3)`` in **RGB** order.
  Files are decoded with ``cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION``
  and converted from OpenCV's BGR: grayscale is replicated to 3 channels,
  an alpha channel is dropped (not composited), 16-bit images are scaled to
  8 bit by OpenCV, and EXIF orientation is *ignored* because benchmark
  annotations refer to the stored pixel layout (as MATLAB's ``imread`` does).
* Boxes are float64 ``x, y, w, h`` in OTB's 1-based pixel convention, exactly
  as the files give them. VOT 8-value polygons become the axis-aligned
  bounding box of the polygon (min/max of the corners, no coordinate shift).
* ``T`` (``Sequence.num_frames``) is the number of evaluated frames:
  ``min(#frames, #GT rows)``; OTB evaluates frames ``1..N_gt`` when the ground
  truth is shorter (Diving, Football1). ``frame_paths`` is truncated to ``T``.
* Every bad input raises :class:`DataError` (a ``ValueError``) with one line
  ``<file>:<line>[:<column>]: <what is wrong>``.
* Pixels are decoded by :mod:`jaxsal.frames`: :func:`jaxsal.frames.iter_chunks`
  streams any length of footage chunk by chunk (the tracker's way);
  :func:`load_frames` here decodes a short sequence into memory. Nothing is
  written to disk unless ``cache=True`` (a bounded, least-recently-used cache).

Example:
    >>> seqs = list_sequences("../shared/data/otb")            # doctest: +SKIP
    >>> frames = load_frames(seqs[0])  # doctest: +SKIP

``frames`` is ``(T, H, W, 3)`` uint8 RGB, in memory.
"""

from __future__ import annotations

import dataclasses
import os
import re
from collections.abc import Iterator, Mapping
from collections.abc import Sequence as _Seq
from pathlib import Path
from types import MappingProxyType

import cv2
import numpy as np

from jaxsal.io import NUMBER_RE, DataError, parse_table, read_lines

__all__ = [
    "DataError", "Sequence", "read_groundtruth", "read_attributes", "parse_box",
    "load_sequence", "list_sequences", "image_folder", "video_file", "open_input",
    "load_frames", "iter_frame_chunks", "decode_image", "cache_root", "IMAGE_EXTENSIONS", "UAV123_SPLITS",
    "read_flags",
]

IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp",
                    ".ppm", ".pgm", ".pnm")
_GT_NAMES = ("groundtruth_rect.txt", "groundtruth.txt")
_TARGET_RE = re.compile(r"^groundtruth_rect\.(\d+)\.txt$")



@dataclasses.dataclass(frozen=True, eq=False)
class Sequence:
    """One tracking target: where its frames are and its ground truth.

    Attributes:
        name: Target name, e.g. ``"Girl"`` or ``"Jogging-2"``.
        frame_paths: ``T`` image paths in frame order, or ``None`` for a video.
        video_path: The video file, or ``None`` for image frames.
        groundtruth: ``(T, 4)`` float64 ``x, y, w, h`` (read-only; may contain
            NaN rows, which the metrics treat as invalid frames), or ``None``
            for inputs without annotations.
        attributes: OTB attribute codes (``"IV"``, ``"OCC"``, ...), may be empty.
        init_box: ``(4,)`` float64 box of frame 1 (``groundtruth[0]`` when there
            is ground truth, else the box given by ``--init``).
        num_frames: ``T``, the number of frames that are tracked and evaluated.
        flags: per-frame annotations of the benchmark, ``name -> (T,)`` int
            arrays (read-only): GOT-10k's ``absence``, ``cover``,
            ``cut_by_image``; LaSOT's ``full_occlusion``, ``out_of_view``;
            VOT's tags (``occlusion``, ``camera_motion``, ...); UAV123's
            ``out_of_view`` (its NaN rows). Empty for OTB.

    Frozen; compared by identity (``eq=False``) because it holds arrays.
    """

    name: str
    frame_paths: tuple[Path, ...] | None
    video_path: Path | None
    groundtruth: np.ndarray | None
    attributes: tuple[str, ...] = ()
    init_box: np.ndarray | None = None
    num_frames: int = 0
    flags: Mapping[str, np.ndarray] = dataclasses.field(default_factory=lambda: MappingProxyType({}))


# ----------------------------------------------------------------- text files
def read_groundtruth(path: str | os.PathLike) -> np.ndarray:
    """Reads an OTB / VOT / UAV123 ground-truth file.

    Comma, tab or space delimiters, LF / CRLF / CR line ends, a UTF-8 BOM and
    trailing blank lines are accepted. ``NaN`` is kept (an invalid frame for
    :mod:`jaxsal.metrics`); ``inf`` is rejected.

    Returns:
        ``(T, 4)`` float64 ``x, y, w, h``; an 8-value polygon becomes its
        axis-aligned box ``(min x, min y, max x - min x, max y - min y)``.

    Raises:
        DataError: missing file, wrong column count, text in a number, empty.
    """
    path = Path(path)
    for i, line in enumerate(read_lines(path), start=1):
        if line.lstrip("\ufeff").startswith("m"):
            raise DataError(f"{path}:{i}: a VOT segmentation mask ('m...'), not a box or polygon: jaxsal tracks "
                            "boxes (use VOT2016-2019's polygon ground truth, or convert the masks to boxes)")
        break
    table = parse_table(path, (4, 8))
    if table.shape[1] == 8:
        xs, ys = table[:, 0::2], table[:, 1::2]
        x0, y0 = xs.min(axis=1), ys.min(axis=1)
        table = np.stack([x0, y0, xs.max(axis=1) - x0, ys.max(axis=1) - y0], axis=1)
    return table


def read_attributes(path: str | os.PathLike) -> dict[str, list[str]]:
    """Reads ``attributes.tsv`` (header ``sequence IV OPR ...``, then 0/1 flags).

    Returns ``{sequence name: [codes whose flag is 1]}``; raises
    :class:`DataError` naming the file, line and column of a malformed entry.
    """
    path = Path(path)
    lines = read_lines(path)
    if not lines:
        raise DataError(f"{path}: empty attribute file")
    header = lines[0].rstrip().split("\t")
    if len(header) < 2:
        raise DataError(f"{path}:1: expected a tab-separated header 'sequence<TAB>IV<TAB>...'")
    out: dict[str, list[str]] = {}
    for i, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        cells = line.rstrip().split("\t")
        if len(cells) != len(header):
            raise DataError(f"{path}:{i}: {len(cells)} columns, header has {len(header)}")
        flags = []
        for j, (code, v) in enumerate(zip(header[1:], cells[1:]), start=2):
            if v.strip() not in ("0", "1"):
                raise DataError(f"{path}:{i}:{j}: attribute flag must be 0 or 1, got {v!r}")
            if v.strip() == "1":
                flags.append(code.strip())
        out[cells[0].strip()] = flags
    return out


def parse_box(box: str | _Seq[float] | np.ndarray) -> np.ndarray:
    """Parses ``"x,y,w,h"`` (``--init``) or 4 numbers to ``(4,)`` float64; needs ``w, h > 0``."""
    if isinstance(box, str):
        parts = [p for p in re.split(r"[,\s]+", box.strip()) if p]
        if len(parts) != 4 or not all(NUMBER_RE.match(p) for p in parts):
            raise ValueError(f"initial box must be 'x,y,w,h', got {box!r}")
        box = [float(p) for p in parts]
    arr = np.asarray(box, dtype=np.float64).reshape(-1)
    if arr.shape != (4,) or not np.all(np.isfinite(arr)) or arr[2] <= 0 or arr[3] <= 0:
        raise ValueError(f"initial box must be 4 finite numbers x,y,w,h with w,h > 0, got {box!r}")
    return arr


# ----------------------------------------------------------------- folders
def _natural_key(p: Path) -> tuple:
    parts = re.split(r"(\d+)", p.name)  # odd positions are the digit runs
    return tuple(int(t) if i % 2 else t.lower() for i, t in enumerate(parts))


def _list_images(folder: Path) -> list[Path]:
    if not folder.is_dir():
        raise DataError(f"{folder}: folder not found")
    imgs = [p for p in folder.iterdir()
            if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS and not p.name.startswith(".")]
    return sorted(imgs, key=_natural_key)


def _targets(seq_dir: Path) -> list[int]:
    return sorted(int(m.group(1)) for p in seq_dir.iterdir() if (m := _TARGET_RE.match(p.name)))


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _attributes_near(seq_dir: Path) -> dict[str, list[str]]:
    for tsv in (seq_dir / "attributes.tsv", seq_dir.parent / "attributes.tsv"):
        if tsv.is_file():
            return read_attributes(tsv)
    return {}


# Split sequences of UAV123 (one frames folder, several annotated ranges): name -> (folder, first, last
# frame, 1-based, inclusive), from the UAV123 toolkit's configSeqs.m as the got10k toolkit's uav123.json
# lists them. Every other UAV123 / UAV20L sequence is its whole folder.
UAV123_SPLITS: Mapping[str, tuple[str, int, int]] = MappingProxyType({
    "bird1_1": ("bird1", 1, 253), "bird1_2": ("bird1", 775, 1477), "bird1_3": ("bird1", 1573, 2437),
    "car1_1": ("car1", 1, 751), "car1_2": ("car1", 751, 1627), "car1_3": ("car1", 1627, 2629),
    "car6_1": ("car6", 1, 487), "car6_2": ("car6", 487, 1807), "car6_3": ("car6", 1807, 2953),
    "car6_4": ("car6", 2953, 3925), "car6_5": ("car6", 3925, 4861), "car8_1": ("car8", 1, 1357),
    "car8_2": ("car8", 1357, 2575), "car16_1": ("car16", 1, 415), "car16_2": ("car16", 415, 1993),
    "group1_1": ("group1", 1, 1333), "group1_2": ("group1", 1333, 2515), "group1_3": ("group1", 2515, 3925),
    "group1_4": ("group1", 3925, 4873), "group2_1": ("group2", 1, 907), "group2_2": ("group2", 907, 1771),
    "group2_3": ("group2", 1771, 2683), "group3_1": ("group3", 1, 1567), "group3_2": ("group3", 1567, 2827),
    "group3_3": ("group3", 2827, 4369), "group3_4": ("group3", 4369, 5527), "person2_1": ("person2", 1, 1189),
    "person2_2": ("person2", 1189, 2623), "person4_1": ("person4", 1, 1501), "person4_2": ("person4", 1501, 2743),
    "person5_1": ("person5", 1, 877), "person5_2": ("person5", 877, 2101), "person7_1": ("person7", 1, 1249),
    "person7_2": ("person7", 1249, 2065), "person8_1": ("person8", 1, 1075), "person8_2": ("person8", 1075, 1525),
    "person12_1": ("person12", 1, 601), "person12_2": ("person12", 601, 1621), "person14_1": ("person14", 1, 847),
    "person14_2": ("person14", 847, 1813), "person14_3": ("person14", 1813, 2923),
    "person17_1": ("person17", 1, 1501), "person17_2": ("person17", 1501, 2347), "person19_1": ("person19", 1, 1243),
    "person19_2": ("person19", 1243, 2791), "person19_3": ("person19", 2791, 4357), "truck4_1": ("truck4", 1, 577),
    "truck4_2": ("truck4", 577, 1261), "uav1_1": ("uav1", 1, 1555), "uav1_2": ("uav1", 1555, 2377),
    "uav1_3": ("uav1", 2473, 3469),
})
_FRAME_DIRS = ("img", "color")  # OTB / LaSOT, VOT2016+
_LABEL_FLAGS = ("absence", "cover", "cut_by_image")  # GOT-10k: <name>.label, one integer per frame
_LINE_FLAGS = ("full_occlusion", "out_of_view")  # LaSOT: <name>.txt, one comma-separated line


def _frames_dir(seq_dir: Path) -> Path:
    """Where the frames are: ``img/``, ``color/``, the ``sequence`` file's ``channels.color``, or the folder."""
    for d in _FRAME_DIRS:
        if (seq_dir / d).is_dir():
            return seq_dir / d
    meta = seq_dir / "sequence"
    if meta.is_file():
        for line in read_lines(meta):
            key, _, value = line.partition("=")
            if key.strip() == "channels.color" and value.strip():
                return seq_dir / Path(value.strip()).parent
    return seq_dir


def _integers(path: Path, values: list[str]) -> np.ndarray:
    out = []
    for j, v in enumerate(values, start=1):
        if not NUMBER_RE.match(v) or not float(v).is_integer():
            raise DataError(f"{path}:{j}: expected an integer flag per frame, got {v!r}")
        out.append(int(float(v)))
    return np.asarray(out, np.int64)


def read_flags(seq_dir: str | os.PathLike, n_frames: int) -> dict[str, np.ndarray]:
    """The per-frame annotations of a sequence folder, ``name -> (n_frames,)`` int64.

    GOT-10k's ``absence.label`` / ``cover.label`` / ``cut_by_image.label`` (one
    integer a line), LaSOT's ``full_occlusion.txt`` / ``out_of_view.txt`` (one
    comma-separated line) and VOT's ``*.tag`` (0/1 a line; VOT leaves trailing
    zeros out, so a short tag file is padded with 0). A label or LaSOT file
    shorter than ``n_frames`` is a :class:`DataError`; longer ones are cut.
    """
    seq_dir = Path(seq_dir)
    flags: dict[str, np.ndarray] = {}
    for name in _LABEL_FLAGS:
        path = seq_dir / f"{name}.label"
        if path.is_file():
            flags[name] = _integers(path, [ln.strip() for ln in read_lines(path)])
    for name in _LINE_FLAGS:
        path = seq_dir / f"{name}.txt"
        if path.is_file():
            flags[name] = _integers(path, [v for v in re.split(r"[,\s]+", " ".join(read_lines(path))) if v])
    for path in sorted(seq_dir.glob("*.tag")):
        v = _integers(path, [ln.strip() for ln in read_lines(path) if ln.strip()])
        flags[path.stem] = np.pad(v, (0, max(0, n_frames - len(v))))
    for name, v in flags.items():
        if len(v) < n_frames:
            file = f"{name}.label" if name in _LABEL_FLAGS else f"{name}.txt"
            raise DataError(f"{seq_dir / file}: {len(v)} flags for {n_frames} frames")
        flags[name] = _readonly(np.ascontiguousarray(v[:n_frames]))
    return flags


def _absent(flags: Mapping[str, np.ndarray]) -> np.ndarray | None:
    """Frames the benchmark's own toolkit does not score as tracked: GOT-10k ``cover == 0``
    (or ``absence == 1``), LaSOT ``full_occlusion | out_of_view``; ``None`` when none is known."""
    if "cover" in flags:
        return flags["cover"] == 0
    if "absence" in flags:
        return flags["absence"] == 1
    if "full_occlusion" in flags or "out_of_view" in flags:
        return np.logical_or(flags.get("full_occlusion", 0) == 1, flags.get("out_of_view", 0) == 1)
    return None


def _build(name: str, frames: list[Path], gt_path: Path, *, flag_dir: Path | None, attributes: Mapping,
           nan_flag: str | None = None) -> Sequence:
    """A :class:`Sequence` from its frames and ground-truth file (the rules in the module docstring)."""
    gt = read_groundtruth(gt_path)
    if not (np.all(np.isfinite(gt[0])) and gt[0, 2] > 0 and gt[0, 3] > 0):
        raise DataError(f"{gt_path}:1: the first box must be finite with w, h > 0 to initialise "
                        f"a tracker (NaN rows are allowed later), got {gt[0].tolist()}")
    init = _readonly(gt[0].copy())
    if len(gt) == 1 and len(frames) > 1:  # frame 1 annotated only (GOT-10k's test split): track them all
        flags = read_flags(flag_dir, len(frames)) if flag_dir is not None else {}
        return Sequence(name=name, frame_paths=tuple(frames), video_path=None, groundtruth=None,
                        attributes=tuple(attributes.get(name, ())), init_box=init, num_frames=len(frames),
                        flags=MappingProxyType(flags))
    t = min(len(frames), len(gt))
    gt = np.ascontiguousarray(gt[:t])
    flags = read_flags(flag_dir, t) if flag_dir is not None else {}
    absent = _absent(flags)
    if absent is not None:
        absent = absent.copy()
        absent[0] = False  # frame 1 initialises the tracker
        gt[absent] = np.nan
    if nan_flag is not None:
        flags[nan_flag] = _readonly(np.isnan(gt).any(axis=1).astype(np.int64))
    return Sequence(name=name, frame_paths=tuple(frames[:t]), video_path=None, groundtruth=_readonly(gt),
                    attributes=tuple(attributes.get(name, ())), init_box=init, num_frames=t,
                    flags=MappingProxyType(flags))


def load_sequence(path: str | os.PathLike, target: int | None = None, *,
                  attributes: dict[str, list[str]] | None = None, start_frame: int = 1) -> Sequence:
    """Loads one annotated sequence folder (OTB, VOT, GOT-10k, LaSOT; the module docstring's layouts).

    Frames are ``<path>/img/*``, ``<path>/color/*`` (or where a VOT ``sequence``
    file points), or images directly in ``<path>``, in natural order. Ground
    truth is ``groundtruth_rect.<target>.txt`` when ``target`` is given, else
    ``groundtruth_rect.txt`` or ``groundtruth.txt``. A path ``.../Jogging-2``
    that is not a folder means ``.../Jogging``, target 2. Per-frame flags
    (GOT-10k labels, LaSOT occlusion files, VOT tags) are read into
    :attr:`Sequence.flags`; frames the benchmark marks as target-absent get
    NaN ground truth rows.

    Args:
        path: The sequence folder.
        target: Which target of a multi-target folder (1-based).
        attributes: ``{name: codes}``; default ``attributes.tsv`` in the folder
            or its parent, when present.
        start_frame: 1-based frame that GT row 1 belongs to; the files do not
            say it, OTB-100's ``configSeqs.m`` does (David 300, BlurCar1 247,
            BlurCar4 18; all others here start at 1).

    Returns:
        The :class:`Sequence`, named ``<folder>`` or ``<folder>-<target>``;
        :class:`DataError` for a missing folder, no frames, or bad/ambiguous GT.
    """
    seq_dir = Path(path)
    if not seq_dir.is_dir() and target is None:
        m = re.match(r"^(.*)-(\d+)$", seq_dir.name)
        if m and (seq_dir.parent / m.group(1)).is_dir():
            seq_dir, target = seq_dir.parent / m.group(1), int(m.group(2))
    if not seq_dir.is_dir():
        raise DataError(f"{seq_dir}: sequence folder not found")
    if target is not None:
        gt_path, name = seq_dir / f"groundtruth_rect.{target}.txt", f"{seq_dir.name}-{target}"
        if not gt_path.is_file():
            raise DataError(f"{gt_path}: file not found (no target {target} in {seq_dir})")
    else:
        name = seq_dir.name
        found = [seq_dir / n for n in _GT_NAMES if (seq_dir / n).is_file()]
        if found:
            gt_path = found[0]
        elif targets := _targets(seq_dir):
            raise DataError(f"{seq_dir}: {len(targets)} targets (groundtruth_rect.N.txt, "
                            f"N in {targets}); pass target= or use list_sequences")
        else:
            raise DataError(f"{seq_dir}: no ground truth (groundtruth_rect.txt or groundtruth.txt)")
    frames_dir = _frames_dir(seq_dir)
    frames = _list_images(frames_dir)
    if not frames:
        raise DataError(f"{frames_dir}: no image frames ({', '.join(IMAGE_EXTENSIONS)})")
    if start_frame < 1 or start_frame > len(frames):
        raise DataError(f"{seq_dir}: start_frame {start_frame} outside frames 1..{len(frames)}")
    if attributes is None:
        attributes = _attributes_near(seq_dir)
    return _build(name, frames[start_frame - 1:], gt_path, flag_dir=seq_dir, attributes=attributes)


def _is_sequence_dir(d: Path) -> bool:
    return (any((d / n).is_file() for n in _GT_NAMES) or bool(_targets(d))
            or any((d / f).is_dir() for f in _FRAME_DIRS))


def _listed(root: Path, attrs: Mapping) -> list[Sequence]:
    """The sequences a root ``list.txt`` names (GOT-10k, VOT), in its order."""
    lst = root / "list.txt"
    out = []
    for i, line in enumerate(read_lines(lst), start=1):
        name = line.strip()
        if not name:
            continue
        if not (root / name).is_dir():
            raise DataError(f"{lst}:{i}: sequence folder {root / name} not found")
        out.append(load_sequence(root / name, attributes=attrs))
    return out


def _uav(root: Path, version: str, only: str | None = None) -> list[Sequence]:
    """UAV123 as distributed: ``anno/<version>/<seq>.txt`` and ``data_seq/UAV123[_10fps]/<folder>/``
    (``only``: just that sequence)."""
    anno = root / "anno" / version
    data = root / "data_seq" / ("UAV123_10fps" if "10fps" in version.lower() else "UAV123")
    out = []
    files = [anno / f"{only}.txt"] if only else [p for p in anno.iterdir() if p.is_file() and p.suffix == ".txt"]
    for f in sorted(files, key=_natural_key):
        name, folder, first, last = f.stem, f.stem, 1, None
        if not (data / folder).is_dir():
            if version.upper() in ("UAV123", "UAV20L") and name in UAV123_SPLITS:
                folder, first, last = UAV123_SPLITS[name]
            else:
                m = re.match(r"^(.*)_\d+$", name)
                what = (f" (a part of {data / m.group(1)} whose frame range is not known for {version})"
                        if m and (data / m.group(1)).is_dir() else "")
                raise DataError(f"{f}: no frames folder {data / folder}{what}")
        frames = _list_images(data / folder)
        if not frames:
            raise DataError(f"{data / folder}: no image frames ({', '.join(IMAGE_EXTENSIONS)})")
        if len(frames) < first:
            raise DataError(f"{data / folder}: {len(frames)} frames, but {name} starts at frame {first}")
        frames = frames[first - 1:last]
        out.append(_build(name, frames, f, flag_dir=None, attributes={}, nan_flag="out_of_view"))
    if not out:
        raise DataError(f"{anno}: no annotation files (<sequence>.txt)")
    return out


def list_sequences(dataset_dir: str | os.PathLike) -> list[Sequence]:
    """All annotated targets of a dataset folder (any layout of the module docstring).

    * a root ``list.txt`` (GOT-10k, VOT): the sequences it names, in its order;
    * ``anno/`` and ``data_seq/`` (UAV123 as distributed): ``anno/UAV123``
      (else the only version there); ``<root>/anno/UAV20L`` for that version;
    * otherwise every subfolder that is a sequence, sorted by name, and one
      level deeper for folders of sequences (LaSOT's ``<class>/<class>-<n>``,
      GOT-10k's ``val/``). A folder with ``groundtruth_rect.1.txt`` ...
      ``.N.txt`` yields targets ``<name>-1`` ... ``<name>-N`` (its
      ``groundtruth_rect.txt``, if any, is ignored: OTB ships it as a copy of
      target 1). Subfolders without frames and without ground truth are
      skipped; ``attributes.tsv`` is read when present.

    Raises:
        DataError: missing folder, no sequences, or a broken sequence.
    """
    root = Path(dataset_dir)
    if not root.is_dir():
        raise DataError(f"{root}: dataset folder not found")
    if (root / "anno").is_dir() and (root / "data_seq").is_dir():
        versions = sorted(p.name for p in (root / "anno").iterdir() if p.is_dir())
        version = "UAV123" if "UAV123" in versions else (versions[0] if len(versions) == 1 else None)
        if version is None:
            raise DataError(f"{root / 'anno'}: annotation sets {versions}: pass {root / 'anno'}/<set> to choose one")
        return _uav(root, version)
    if root.parent.name == "anno" and (root.parent.parent / "data_seq").is_dir():
        return _uav(root.parent.parent, root.name)
    tsv = root / "attributes.tsv"
    attrs = read_attributes(tsv) if tsv.is_file() else {}
    if (root / "list.txt").is_file():
        out = _listed(root, attrs)
        if out:
            return out
    out: list[Sequence] = []
    subs = sorted((p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")), key=_natural_key)
    for sub in subs:
        if targets := _targets(sub):
            out.extend(load_sequence(sub, t, attributes=attrs) for t in targets)
        elif _is_sequence_dir(sub):
            out.append(load_sequence(sub, attributes=attrs))
        elif (sub / "list.txt").is_file():
            out.extend(_listed(sub, attrs))
        else:  # a folder of sequences (LaSOT's classes)
            kids = sorted((k for k in sub.iterdir() if k.is_dir() and not k.name.startswith(".")
                           and _is_sequence_dir(k)), key=_natural_key)
            out.extend(load_sequence(k, attributes=attrs) for k in kids)
    if not out:
        raise DataError(f"{root}: no sequences (OTB <seq>/img/ + groundtruth_rect.txt, VOT / GOT-10k <seq>/ + "
                        "groundtruth.txt, LaSOT <class>/<class>-<n>/, UAV123 anno/ + data_seq/)")
    return out


def image_folder(path: str | os.PathLike, init_box, *, name: str | None = None) -> Sequence:
    """A plain folder of images without ground truth; ``init_box`` is frame 1's box."""
    folder = Path(path)
    frames = _list_images(folder)
    if not frames:
        raise DataError(f"{folder}: no image frames ({', '.join(IMAGE_EXTENSIONS)})")
    return Sequence(name=name or folder.name, frame_paths=tuple(frames), video_path=None,
                    groundtruth=None, init_box=_readonly(parse_box(init_box)),
                    num_frames=len(frames))


def video_file(path: str | os.PathLike, init_box, *, name: str | None = None,
               count_frames: bool = True) -> Sequence:
    """A video file read with ``cv2.VideoCapture``.

    Args:
        path: The video file.
        init_box: Frame 1's box ``x, y, w, h``.
        name: Sequence name (default the file's stem).
        count_frames: ``True``: ``num_frames`` is counted by grabbing every
            frame (exact, one pass of decoding). ``False``: the container's
            frame count is trusted when it gives one and only frame 1 is
            decoded here; a video that then ends early stops a stream with
            ``<video>: frame k of n cannot be decoded`` after the frames
            before it, and frames past the count are not read.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: video file not found")
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise DataError(f"{path}: cannot open as a video")
        n = 0 if count_frames else int(max(cap.get(cv2.CAP_PROP_FRAME_COUNT), 0))
        if not cap.grab():
            n = 0
        elif n <= 0:
            n = 1
            while cap.grab():
                n += 1
    finally:
        cap.release()
    if n == 0:
        raise DataError(f"{path}: video has no decodable frames")
    return Sequence(name=name or path.stem, frame_paths=None, video_path=path, groundtruth=None,
                    init_box=_readonly(parse_box(init_box)), num_frames=n)


def open_input(path: str | os.PathLike, init_box=None, *, target: int | None = None,
               count_frames: bool = True) -> Sequence:
    """What a command line gets: a sequence folder, an image folder or a video.

    A folder with ground truth (or ``.../Jogging-2``) is :func:`load_sequence`, a
    UAV123 annotation file ``<root>/anno/UAV123/<seq>.txt`` is that sequence
    (``init_box``, if given, replaces frame 1's GT box as the initial box);
    a folder of images without ground truth is :func:`image_folder` and a file
    is :func:`video_file` (``count_frames`` passed on), both of which need
    ``init_box``.
    """
    p = Path(path)
    if p.is_file() and p.suffix == ".txt" and p.parent.parent.name == "anno" and (p.parents[2] / "data_seq").is_dir():
        seq = _uav(p.parents[2], p.parent.name, only=p.stem)[0]  # a UAV123 annotation file names its sequence
        return seq if init_box is None else dataclasses.replace(seq, init_box=_readonly(parse_box(init_box)))
    annotated = p.is_dir() and (any((p / n).is_file() for n in _GT_NAMES) or _targets(p))
    if annotated or (not p.exists() and re.match(r"^.*-\d+$", p.name)):
        seq = load_sequence(p, target)
        return seq if init_box is None else dataclasses.replace(seq, init_box=_readonly(parse_box(init_box)))
    if not p.exists():
        raise DataError(f"{p}: no such file or folder")
    if init_box is None:
        raise DataError(f"{p}: no ground truth here, so an initial box (--init x,y,w,h) is needed")
    return image_folder(p, init_box) if p.is_dir() else video_file(p, init_box, count_frames=count_frames)


# ----------------------------------------------------------------- frames (decoded by jaxsal.frames)
def cache_root(cache_dir: str | os.PathLike | None = None) -> Path:
    """``cache_dir``, else ``$JAXSAL_CACHE``, else ``~/.cache/jaxsal``."""
    if cache_dir is not None:
        return Path(cache_dir)
    env = os.environ.get("JAXSAL_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "jaxsal"


def decode_image(path: str | os.PathLike) -> np.ndarray:
    """Decodes one image file to ``(H, W, 3)`` uint8 RGB (the module's conventions).

    The same as :func:`jaxsal.frames.decode_image`, which the streams use.
    """
    from jaxsal.frames import decode_image as decode  # lazy: frames imports this module

    return decode(path)


def load_frames(seq: Sequence, *, cache_dir: str | os.PathLike | None = None,
                cache: bool = False) -> np.ndarray:
    """Decodes the ``T`` frames of ``seq`` into memory (for short sequences and tests).

    Footage of any length is better streamed with
    :func:`jaxsal.frames.iter_chunks`, whose memory does not grow with ``T``.

    Args:
        seq: The sequence.
        cache_dir: Cache root (default ``$JAXSAL_CACHE`` or ``~/.cache/jaxsal``).
        cache: ``True`` uses the bounded frame cache of :mod:`jaxsal.frames`
            (an entry per sequence under ``<cache root>/frames``, keyed by the
            files' resolved paths, mtimes and sizes, written atomically, the
            least recently used evicted beyond ``$JAXSAL_CACHE_MAX``): a hit is
            memory-mapped, a miss is decoded and written. ``False`` (default)
            writes nothing.

    Returns:
        ``(T, H, W, 3)`` uint8 RGB, read-only (``np.array(x)`` for a writable
        copy). :class:`DataError` for an unreadable / truncated image, mixed
        frame sizes, or a video shorter than ``seq.num_frames``.
    """
    from jaxsal.frames import cached_frames, iter_chunks

    if seq.num_frames <= 0 or (seq.frame_paths is None and seq.video_path is None):
        raise DataError(f"{seq.name}: sequence has no frames")
    if cache and (hit := cached_frames(seq, cache_dir=cache_dir)) is not None:
        return hit
    out, t = None, 0
    for c in iter_chunks(seq, 32, cache=cache_root(cache_dir) if cache else None):
        if out is None:
            out = np.empty((seq.num_frames, *c.shape[1:]), np.uint8)
        out[t:t + len(c)] = c
        t += len(c)
    return _readonly(out)


def iter_frame_chunks(seq: Sequence, chunk: int, *, cache_dir: str | os.PathLike | None = None,
                      cache: bool = False) -> Iterator[tuple[int, np.ndarray]]:
    """Yields ``(start, frames[start:start + chunk])``, decoded ahead in a thread.

    Deprecated: use :func:`jaxsal.frames.iter_chunks`, which this wraps (same
    chunks, errors and cleanup). ``cache`` as in :func:`load_frames`.
    """
    from jaxsal.frames import iter_chunks

    start = 0
    for c in iter_chunks(seq, chunk, cache=cache_root(cache_dir) if cache else None):
        yield start, c
        start += len(c)
