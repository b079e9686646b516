"""jaxsal in the GOT-10k toolkit (``got10k`` on the package index; ``pip install "jaxsal[got10k]"``).

:class:`JaxsalTracker` is a ``got10k.trackers.Tracker``, so every experiment
of the toolkit runs it::

    from got10k.experiments import ExperimentOTB
    from jaxsal.toolkits.got10k import JaxsalTracker

    tracker = JaxsalTracker("full", n_particles=256)          # name "jaxsal-full"
    e = ExperimentOTB("data/OTB", version=2015, result_dir="results", report_dir="reports")
    e.run(tracker)
    e.report([tracker.name])

Conventions: the toolkit hands ``init`` / ``update`` PIL RGB images and boxes
``(x, y, w, h)`` as its annotation files give them (OTB's 1-based pixels),
and expects boxes back in the same convention; :class:`JaxsalTracker` keeps
them (it converts to and from :class:`jaxsal.Tracker`'s OpenCV boxes).

``track`` (what the experiments call, once per sequence) runs the sequence as
``jaxsal eval`` does by default (``streamed=True``): frames decoded by
jaxsal (OpenCV) in a background thread, ``config.chunk`` frames per
compiled call, the same key; the boxes are then exactly ``jaxsal eval``'s
and the times are steady-state per frame (compile apart). ``streamed=False``
(or ``visualize=True``) uses the toolkit's own loop: PIL decodes each frame
and ``init`` / ``update`` are called frame by frame (PIL's JPEG decoder may
differ from OpenCV's by a grey level, so the boxes may differ slightly).

``ExperimentOTB(root)`` itself builds got10k's OTB dataset with
``download=True``: on a folder that holds only some of the version's
sequences it tries to download the rest. :func:`experiment_otb` is the same
experiment over the sequences jaxsal finds in any folder it reads (OTB, VOT,
GOT-10k, LaSOT, UAV123 layouts; :func:`jaxsal.datasets.list_sequences`),
downloading nothing. The toolkit's scoring rules differ from jaxsal's OTB
rules only on invalid frames (see :mod:`jaxsal.metrics` and
docs/integrations.md).
"""

from __future__ import annotations

import contextlib
import io
import os
from pathlib import Path

import numpy as np

try:
    from got10k.experiments import ExperimentOTB
    from got10k.trackers import Tracker as _Got10kTracker
except ImportError as _exc:  # the optional package
    raise ImportError(f"jaxsal.toolkits.got10k needs the got10k package ({_exc}): pip install 'jaxsal[got10k]'") from _exc

from jaxsal.datasets import Sequence, list_sequences
from jaxsal.opencv import Tracker

__all__ = ["JaxsalTracker", "SequenceDataset", "experiment_otb"]

_CV = np.array([1.0, 1.0, 0.0, 0.0])  # OTB 1-based minus this = OpenCV 0-based


class JaxsalTracker(_Got10kTracker):
    """A ``got10k.trackers.Tracker`` running :class:`jaxsal.Tracker`.

    Args:
      mode: a preset of :data:`jaxsal.presets.PRESETS` (default ``"full"``).
      name: the tracker's name in the result folders (default ``jaxsal-<mode>``,
        as ``jaxsal eval`` names it).
      seed: the tracker's seed (``jaxsal eval --seed``); the tracker is
        deterministic for a seed, so GOT-10k's three repetitions run once.
      streamed: ``track`` runs a sequence as ``jaxsal eval`` does (default);
        ``False``: the toolkit's frame-by-frame loop.
      **overrides: :class:`~jaxsal.config.TrackerConfig` and
        :class:`~jaxsal.params.TrackerParams` fields (``n_particles=256``, ``lam=20``).
    """

    def __init__(self, mode: str = "full", *, name: str | None = None, seed: int = 0, streamed: bool = True,
                 **overrides):
        super().__init__(name=name or f"jaxsal-{mode}", is_deterministic=True)
        self.seed = int(seed)
        self.streamed = streamed
        self.tracker = Tracker(mode, seed=self.seed, rgb=True, **overrides)

    def init(self, image, box) -> None:
        """Start on ``image`` (PIL or ``(H, W, 3)`` RGB) in ``box`` (the toolkit's ``x, y, w, h``)."""
        self.tracker.init(_rgb(image), np.asarray(box, np.float64) - _CV)

    def update(self, image) -> np.ndarray:
        """The box ``(4,)`` of the next frame, in the toolkit's ``x, y, w, h``."""
        _, box = self.tracker.update(_rgb(image))
        return np.asarray(box, np.float64) + _CV

    def track(self, img_files, box, visualize: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """``(boxes (T, 4), seconds per frame (T,))`` of one sequence; frame 0's box is ``box``."""
        if not self.streamed or visualize:
            return super().track(img_files, box, visualize=visualize)
        import jax

        from jaxsal.runner import run_sequence

        box = np.asarray(box, np.float64)
        seq = Sequence(name=Path(img_files[0]).parent.name, frame_paths=tuple(Path(f) for f in img_files),
                       video_path=None, groundtruth=None, init_box=box, num_frames=len(img_files))
        res = run_sequence(jax.random.key(self.seed), self.tracker.config, self.tracker.params, seq, box)
        boxes = np.array(res.boxes, np.float64)
        boxes[0] = box
        return boxes, np.asarray(res.frame_times, np.float64)


def _rgb(image) -> np.ndarray:
    a = np.asarray(image.convert("RGB") if hasattr(image, "convert") else image)
    return np.ascontiguousarray(a, dtype=np.uint8)


class SequenceDataset:
    """A got10k-style dataset (``len``, ``[i]`` or ``[name]`` -> ``(img_files, anno)``,
    ``seq_names``) over :class:`jaxsal.datasets.Sequence` objects with ground truth.

    ``anno`` is the ``(T, 4)`` ground truth as jaxsal reads it (frames
    ``1..N_gt``, NaN rows where the benchmark marks the target absent).
    """

    def __init__(self, sequences: list[Sequence]):
        self.sequences = [s for s in sequences if s.groundtruth is not None and s.frame_paths is not None]
        self.seq_names = [s.name for s in self.sequences]

    def __len__(self) -> int:
        return len(self.sequences)

    def __getitem__(self, index):
        if isinstance(index, str):
            index = self.seq_names.index(index)
        s = self.sequences[index]
        return [os.fspath(p) for p in s.frame_paths], np.array(s.groundtruth, np.float64)


class _FolderOTB(ExperimentOTB):
    """``ExperimentOTB`` whose dataset is what jaxsal reads in a folder (no download)."""

    def __init__(self, root_dir, version, result_dir, report_dir, sequences):
        # ExperimentOTB.__init__ would build got10k's OTB(root_dir, version, download=True)
        self.dataset = SequenceDataset(list_sequences(root_dir) if sequences is None else sequences)
        self.result_dir = os.path.join(result_dir, "OTB" + str(version))
        self.report_dir = os.path.join(report_dir, "OTB" + str(version))
        self.nbins_iou = 21
        self.nbins_ce = 51


def experiment_otb(root_dir, version=2015, result_dir="results", report_dir="reports", *,
                   sequences: list[Sequence] | None = None, quiet: bool = False) -> ExperimentOTB:
    """got10k's ``ExperimentOTB`` (its ``run``, ``report``, ``show`` and rules) over the
    sequences of ``root_dir`` as :func:`jaxsal.datasets.list_sequences` finds them.

    Args:
      root_dir: any dataset folder jaxsal reads; nothing is downloaded.
      version: only names the result folders (``<result_dir>/OTB<version>/``), as in got10k.
      result_dir, report_dir: as for ``ExperimentOTB``.
      sequences: these :class:`~jaxsal.datasets.Sequence` objects instead of the folder's.
      quiet: silence the toolkit's progress prints while building.
    """
    with contextlib.redirect_stdout(io.StringIO()) if quiet else contextlib.nullcontext():
        return _FolderOTB(root_dir, version, result_dir, report_dir, sequences)
