"""Image gradients for a shape cue beside colour: orientation bins and magnitudes.

The paper's conclusion names "other effective features" beside colour and
saliency as the way to robustness; the strongest classical trackers pair
colour with histograms of oriented gradients (HOG). Here a frame's intensity
gets central-difference gradients, an **unsigned** orientation
``theta = atan2(g_y, g_x) mod pi`` quantised into ``n`` bins (bin ``k``
covers ``[k pi / n, (k + 1) pi / n)``), and the magnitude ``sqrt(g_x^2 + g_y^2)``
(intensity in ``[0, 1]`` per pixel). A box's descriptor is then the
magnitude-weighted orientation histogram of each cell of a grid over the box
(:func:`jaxsal.histogram.box_gradient_histogram`), the same scatter-add as the
colour histograms.

Example:
    >>> import jax.numpy as jnp
    >>> from jaxsal.gradient import orientation_bins
    >>> ramp = jnp.tile(jnp.arange(6.0), (4, 1)) / 6   # intensity rising to the right
    >>> bins, mag = orientation_bins(ramp, 4)
    >>> int(bins[2, 2]), round(float(mag[2, 2]), 3)
    (0, 0.167)
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from jaxsal.color import atan2

__all__ = ["orientation_bins"]


def orientation_bins(intensity: ArrayLike, n_bins: int) -> tuple[jax.Array, jax.Array]:
    """Unsigned gradient orientation bins and magnitudes of an ``(H, W)`` intensity map.

    Central differences inside, one-sided at the border (edge replication), each
    halved so a unit step over one pixel gives magnitude 1/2 per side.

    Args:
      intensity: ``(H, W)`` float map (e.g. in ``[0, 1]``).
      n_bins: orientation bins over ``[0, pi)`` (static).

    Returns:
      ``(bins, magnitude)``: ``(H, W)`` int32 in ``[0, n_bins)`` and float32 ``>= 0``.
    """
    if int(n_bins) < 1:
        raise ValueError(f"n_bins must be >= 1, got {n_bins}")
    f = jnp.asarray(intensity, jnp.float32)
    p = jnp.pad(f, 1, mode="edge")
    gx = 0.5 * (p[1:-1, 2:] - p[1:-1, :-2])
    gy = 0.5 * (p[2:, 1:-1] - p[:-2, 1:-1])
    mag = jnp.sqrt(gx * gx + gy * gy)
    theta = jnp.mod(atan2(gy, gx), jnp.float32(jnp.pi))  # unsigned: [0, pi)
    bins = jnp.floor(theta * (int(n_bins) / jnp.pi)).astype(jnp.int32)
    return jnp.clip(bins, 0, int(n_bins) - 1), mag
