"""Unconstrained coordinates for the tracker's float parameters (an optimiser's view of :data:`PARAM_RANGES`).

A gradient step may land anywhere in ``R^n``; a tracker parameter must stay in
its valid interval (:data:`jaxsal.params.PARAM_RANGES`). Each tuned parameter
``x`` is therefore optimised as an unconstrained ``u`` with

* ``[low, inf)`` (scales, weights, ``lambda``\\ s): ``x = low + exp(u)`` (log for ``low = 0``),
* ``[low, high]`` (rates, fractions, ``velocity``, margins): ``x = low + (high - low) sigmoid(u)``
  (logit),
* ``(-inf, inf)``: ``x = u``.

``u`` is clipped to ``[-U_MAX, U_MAX]`` (``U_MAX = 30``) before the map, so a
runaway step cannot overflow float32 or reach an open bound
(:data:`~jaxsal.params.PARAM_OPEN_LOW`: ``exp(-30) > 0``); beyond the clip the
gradient is 0. A value on a closed bound (``lam_ring = 0``, ``velocity = 0``)
has no finite ``u``: :func:`encode` first moves it inside by :data:`MARGIN`
(absolute for half-lines, a fraction of the interval for bounded ones).

:func:`encode` / :func:`decode` work on NumPy or JAX arrays (``decode`` is
traceable and differentiable: the tuner calls it inside the gradient).

Example:
    >>> import numpy as np
    >>> from jaxsal.tune.transforms import decode, encode, kind
    >>> kind("sigma_pos"), kind("velocity"), kind("svm_l")
    ('log', 'logit', 'log')
    >>> u = encode(["sigma_pos", "velocity"], [0.2, 0.5])
    >>> [round(float(v), 4) for v in u]
    [-1.6094, 0.0]
    >>> [round(float(v), 4) for v in decode(["sigma_pos", "velocity"], u)]
    [0.2, 0.5]
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from jaxsal.params import PARAM_RANGES, TrackerParams

__all__ = ["U_MAX", "MARGIN", "kind", "encode", "decode", "with_values"]

U_MAX = 30.0
MARGIN = 1e-4


def kind(name: str) -> str:
    """The transform of parameter ``name``: ``"log"`` (``[low, inf)``), ``"logit"`` (bounded) or ``"identity"``.

    Raises:
      ValueError: ``name`` is not a :class:`~jaxsal.params.TrackerParams` field.
    """
    if name not in PARAM_RANGES:
        raise ValueError(f"unknown parameter {name!r}")
    low, high = PARAM_RANGES[name]
    if math.isinf(low) and math.isinf(high):
        return "identity"
    if math.isinf(high):
        return "log"
    if math.isinf(low):
        raise ValueError(f"{name}: a range unbounded below and bounded above has no transform here")
    return "logit"


def encode(names: Sequence[str], values: ArrayLike) -> np.ndarray:
    """Parameter values ``(..., n)`` (columns in the order of ``names``) -> unconstrained ``u`` (float32 NumPy).

    Values on (or past) a bound are moved inside by :data:`MARGIN` first.
    """
    x = np.asarray(values, np.float64)
    if x.shape[-1:] != (len(names),):
        raise ValueError(f"values must end in an axis of {len(names)} (one per name), got shape {x.shape}")
    cols = []
    for i, name in enumerate(names):
        low, high = PARAM_RANGES[name]
        v = x[..., i]
        k = kind(name)
        if k == "log":
            cols.append(np.log(np.maximum(v - low, MARGIN)))
        elif k == "logit":
            t = np.clip((v - low) / (high - low), MARGIN, 1.0 - MARGIN)
            cols.append(np.log(t) - np.log1p(-t))
        else:
            cols.append(v)
    u = np.stack(cols, axis=-1) if cols else np.zeros(x.shape, np.float64)
    return np.clip(u, -U_MAX, U_MAX).astype(np.float32)


def decode(names: Sequence[str], u: ArrayLike) -> jax.Array:
    """Unconstrained ``u`` ``(..., n)`` -> parameter values ``(..., n)`` inside their ranges (traceable)."""
    u = jnp.clip(jnp.asarray(u, jnp.float32), -U_MAX, U_MAX)
    cols = []
    for i, name in enumerate(names):
        low, high = PARAM_RANGES[name]
        k = kind(name)
        if k == "log":
            cols.append(low + jnp.exp(u[..., i]))
        elif k == "logit":
            cols.append(low + (high - low) * jax.nn.sigmoid(u[..., i]))
        else:
            cols.append(u[..., i])
    return jnp.stack(cols, axis=-1) if cols else u


def with_values(base: TrackerParams, names: Sequence[str], values: ArrayLike) -> TrackerParams:
    """``base`` with the fields ``names`` replaced by ``values`` ``(n,)`` (traceable; other leaves as float32)."""
    values = jnp.asarray(values, jnp.float32)
    out = {f: jnp.asarray(v, jnp.float32) for f, v in zip(TrackerParams._fields, base)}
    for i, name in enumerate(names):
        out[name] = values[i]
    return TrackerParams(**out)
