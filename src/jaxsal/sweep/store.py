"""The resumable results store of a sweep: one atomic JSON file per (configuration, sequence).

Results live under ``<root>/runs/<sequence>/<id>.json`` and are written when a
sequence finishes (a kill loses at most the sequence in progress). The id
(:func:`config_id`) hashes the tracker config, the parameter values and the
key; the record also carries a *run tag* (:func:`run_tag`): the sequence's
ground truth and what moves results by float round-off (the per-device block
size, the JAX and jaxsal versions). A stored result is reused only if both
match; otherwise it is computed again. The device count is not in the tag:
every configuration runs through the same compiled per-device block, so 1 or
8 devices give the same numbers.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
from collections.abc import Mapping
from pathlib import Path

import jax
import numpy as np

from jaxsal.config import TrackerConfig
from jaxsal.io import atomic_write_text

__all__ = ["config_id", "run_tag", "Store"]


def config_id(config: TrackerConfig, params_row: Mapping[str, float], key: jax.Array) -> str:
    """A stable 16-hex id of one (config, parameter setting, key): the results file name.

    ``TrackerConfig.histogram_gradient`` is left out: it changes derivatives only,
    never a box, so a forward result is the same whatever it is."""
    cfg = dataclasses.asdict(config)
    del cfg["histogram_gradient"]
    blob = json.dumps({
        "config": cfg,
        "params": {k: float(np.float32(v)).hex() for k, v in params_row.items()},
        "key": np.asarray(jax.random.key_data(key)).tolist(),
    }, sort_keys=True, default=str)
    return hashlib.sha1(blob.encode()).hexdigest()[:16]


def _folder(name: str) -> str:
    """A file-system-safe folder name per sequence; names that had to change get a hash (no collisions)."""
    safe = re.sub(r"[^A-Za-z0-9._-]", "_", name)
    return safe if safe == name else f"{safe}-{hashlib.sha1(name.encode()).hexdigest()[:8]}"


def run_tag(seq, block: int) -> dict:
    """What a stored result depends on besides its configuration id: the sequence's
    ground truth and the per-device block size and versions (float round-off)."""
    from jaxsal import __version__

    gt = np.ascontiguousarray(np.asarray(seq.groundtruth, np.float64))
    box = np.ascontiguousarray(np.asarray(seq.init_box, np.float64))
    return {"sequence": seq.name, "num_frames": int(seq.num_frames),
            "groundtruth_sha1": hashlib.sha1(gt.tobytes() + box.tobytes()).hexdigest(),
            "block": int(block), "jax": jax.__version__, "jaxsal": __version__}


class Store:
    """Results of (configuration, sequence) pairs under ``root/runs`` (``root=None``: keeps nothing).

    Args:
      root: the sweep's output folder, or ``None``.
      writer: whether this process writes (process 0 of a multi-process sweep).
    """

    def __init__(self, root: str | Path | None, *, writer: bool = True):
        self.root = None if root is None else Path(root)
        self.writer = writer and self.root is not None

    def _path(self, sequence: str, cid: str) -> Path:
        return self.root / "runs" / _folder(sequence) / f"{cid}.json"

    def load(self, sequence: str, cid: str, tag: dict, per_frame: bool) -> dict | None:
        """The stored record if it is complete and was made for this id and tag; else ``None``."""
        if self.root is None:
            return None
        try:
            rec = json.loads(self._path(sequence, cid).read_text())
        except (OSError, ValueError):
            return None  # absent or damaged: run again
        if not isinstance(rec, dict) or rec.get("config") != cid or rec.get("run") != tag:
            return None
        if not all(isinstance(rec.get(k), (int, float)) for k in ("auc", "precision_20", "success_50")):
            return None
        if per_frame and not (isinstance(rec.get("iou"), list) and len(rec["iou"]) == tag["num_frames"]):
            return None
        return rec

    def save(self, sequence: str, rec: dict) -> None:
        """Write ``rec`` (with its ``config`` id) atomically, if this process writes."""
        if self.writer:
            atomic_write_text(self._path(sequence, rec["config"]), json.dumps(rec))
