"""Box conventions: OTB ``(x, y, w, h)`` outside, ``(cx, cy, w, h)`` inside the kernels.

Benchmark files, results and every public entry point use OTB boxes
``(x, y, w, h)`` with **1-based** pixel coordinates (the top-left pixel is
``(1, 1)``). Inside the traced kernels a box is ``(cx, cy, w, h)`` in
**0-based continuous** coordinates, where pixel ``(row j, col i)`` covers
``[i, i + 1) x [j, j + 1)``: ``cx = x - 1 + w / 2``. OpenCV's trackers use
0-based ``(x, y, w, h)`` (:func:`xywh_to_cv`, :func:`cv_to_xywh`).

All functions broadcast over leading axes and trace (``jit``, ``vmap``).

Example:
    >>> import numpy as np
    >>> from jaxsal.boxes import xywh_to_cxcywh, cxcywh_to_xywh
    >>> c = xywh_to_cxcywh(np.array([10.0, 20.0, 30.0, 40.0]))
    >>> np.asarray(c).tolist(), np.asarray(cxcywh_to_xywh(c)).tolist()
    ([24.0, 39.0, 30.0, 40.0], [10.0, 20.0, 30.0, 40.0])
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

__all__ = ["xywh_to_cxcywh", "cxcywh_to_xywh", "xywh_to_cv", "cv_to_xywh"]


def xywh_to_cxcywh(box: ArrayLike) -> jax.Array:
    """OTB ``(..., 4)`` ``(x, y, w, h)`` (1-based) -> ``(cx, cy, w, h)`` (0-based continuous), float32."""
    b = jnp.asarray(box, jnp.float32)
    return jnp.stack([b[..., 0] - 1.0 + b[..., 2] / 2, b[..., 1] - 1.0 + b[..., 3] / 2, b[..., 2], b[..., 3]], axis=-1)


def cxcywh_to_xywh(box: ArrayLike) -> jax.Array:
    """``(..., 4)`` ``(cx, cy, w, h)`` (0-based continuous) -> OTB ``(x, y, w, h)`` (1-based), float32."""
    b = jnp.asarray(box, jnp.float32)
    return jnp.stack([b[..., 0] + 1.0 - b[..., 2] / 2, b[..., 1] + 1.0 - b[..., 3] / 2, b[..., 2], b[..., 3]], axis=-1)


def xywh_to_cv(box: ArrayLike) -> jax.Array:
    """OTB 1-based ``(x, y, w, h)`` -> OpenCV's 0-based ``(x, y, w, h)``."""
    b = jnp.asarray(box, jnp.float32)
    return b - jnp.asarray([1.0, 1.0, 0.0, 0.0], jnp.float32)


def cv_to_xywh(box: ArrayLike) -> jax.Array:
    """OpenCV's 0-based ``(x, y, w, h)`` -> OTB 1-based ``(x, y, w, h)``."""
    b = jnp.asarray(box, jnp.float32)
    return b + jnp.asarray([1.0, 1.0, 0.0, 0.0], jnp.float32)
