"""Evaluation sweeps: ``P`` tracker settings over a dataset in compiled blocks, sharded over devices.

* :func:`sweep_sequence` (:mod:`~jaxsal.sweep.engine`): one sequence, ``P``
  settings; frame features once per group of settings that share them;
  settings in fixed per-device blocks (identical results on any number of
  devices and processes).
* :func:`evaluate_params` (:mod:`~jaxsal.sweep.evaluate`): every sequence of
  a dataset, OTB scores, resumable through :class:`~jaxsal.sweep.store.Store`.
* :func:`cross_validate` (:mod:`~jaxsal.sweep.cv`): K-fold / leave-one-out
  selection of a setting by sequence folds, scored on the held-out folds.
* :func:`table`, :func:`write_tables` (:mod:`~jaxsal.sweep.tables`).
* :mod:`~jaxsal.sweep.mesh`: the ``"config"`` mesh, placement, agreement
  between processes; :mod:`~jaxsal.sweep.programs`: the compiled programs a
  sweep owns, compile time apart.

Example:
    >>> import jax
    >>> from jaxsal import datasets, params, presets, sweep, synthetic
    >>> clip = synthetic.synthetic_clip(n_frames=6, height=48, width=64)
    >>> seq = datasets.Sequence("clip", None, None, clip.boxes, (), clip.boxes[0], 6)
    >>> cfg, _ = presets.preset("color", n_particles=16, chunk=4)
    >>> res = sweep.evaluate_params(jax.random.key(0), cfg, params.stack_params([{"lam": 10.0}, {"lam": 25.0}]),
    ...                             [seq], load_frames=lambda s: clip.frames, block=2)
    >>> res.auc.shape
    (2, 1)
"""

from jaxsal.params import stack_params
from jaxsal.sweep.cv import CrossValidation, cross_validate, folds
from jaxsal.sweep.engine import DEFAULT_BLOCK, plan, sweep_sequence
from jaxsal.sweep.evaluate import SweepResult, evaluate_params
from jaxsal.sweep.mesh import AXIS, config_mesh
from jaxsal.sweep.programs import Programs, SweepStats, count_compilations
from jaxsal.sweep.store import Store, config_id, run_tag
from jaxsal.sweep.tables import METRICS, table, write_tables

__all__ = [
    "AXIS",
    "DEFAULT_BLOCK",
    "METRICS",
    "CrossValidation",
    "Programs",
    "Store",
    "SweepResult",
    "SweepStats",
    "config_id",
    "config_mesh",
    "count_compilations",
    "cross_validate",
    "evaluate_params",
    "folds",
    "plan",
    "run_tag",
    "stack_params",
    "sweep_sequence",
    "table",
    "write_tables",
]
