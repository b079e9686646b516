"""Box histograms with outside samples masked (the old ``histogram._hard_sums``) against the dropped segment, in one process.

Every box histogram is one scatter-add of its samples' kernel weights into
``seg + bin``. A sample outside the map used to add ``where(inside, weight,
0)`` to its segment; XLA:CPU computed those masked weights in a fusion of
their own per box, re-deriving every sample's position. Now the sample adds
its constant weight to one more segment, dropped afterwards (the kept sums
bit for bit the same). This builds the kernel's ``scan`` (the public
:func:`jaxsal.kernel.build`, precomputed features, 3 chunks of 32 DragonBaby
frames at 640x360, N = 256) of each preset twice in this process, once traced
with each ``_hard_sums``, checks the boxes are bit for bit the same, and times
the two alternating (``--rounds`` rounds, the order swapped every round;
median per frame). XLA flags and lowering as the ``jaxsal`` command sets them
(``jaxsal.xla_flags.apply()``, ``unroll_threefry()``) unless ``--xla-default``.

    .venv/bin/python experiments/ab_histogram.py

Writes experiments/results/ab_histogram.{md,json} (``ab_histogram.xla_default.*`` with ``--xla-default``).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--presets", default="full,fused,color,saliency")
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--xla-default", action="store_true", help="JAX's default XLA flags (no jaxsal.xla_flags.apply())")
    args = ap.parse_args()
    sys.path.insert(0, str(HERE))
    from jaxsal import xla_flags

    if not args.xla_default:
        xla_flags.apply()
        xla_flags.unroll_threefry()
    import _scan_ab
    import jax
    import jax.numpy as jnp

    from jaxsal import histogram

    t_all, load0 = time.time(), os.getloadavg()
    dropped = histogram._hard_sums

    def masked(offsets, weights, seg, n_seg, bin_map, weight_map, box):  # _hard_sums before this change
        flat, inside, idx = histogram._hard_reads(offsets, seg, bin_map, box)
        w = jnp.where(inside, jnp.asarray(weights), 0.0)
        if weight_map is not None:
            w = w * jnp.asarray(weight_map, jnp.float32).reshape(-1)[flat]
        return jax.ops.segment_sum(w, idx, num_segments=n_seg, indices_are_sorted=False)

    @contextlib.contextmanager
    def traced_with(fn):
        histogram._hard_sums = fn
        try:
            yield
        finally:
            histogram._hard_sums = dropped

    variants = {"masked": lambda: traced_with(masked), "dropped": lambda: traced_with(dropped)}
    rows = _scan_ab.compare(args.presets.split(","), variants, args.rounds)
    _scan_ab.report("ab_histogram.xla_default" if args.xla_default else "ab_histogram",
                    "# Box histograms: outside samples masked (before) against added to a dropped segment "
                    "(`histogram._hard_sums`)", "ab_histogram.py", args.xla_default, "each `_hard_sums`",
                    {"masked": "masked", "dropped": "dropped segment"}, rows, args.rounds, t_all, load0)


if __name__ == "__main__":
    main()
