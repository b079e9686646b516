"""JAX's threefry2x32 lowered rolled (its CPU default) against unrolled (``jaxsal.xla_flags.unroll_threefry``), in one process.

The tracker's step draws its particle noise, the resampling's offsets and
the ASVM's samples with ``jax.random`` every frame; on the CPU JAX lowers the
threefry hash as a rolled ``while`` loop of 5 trips. This builds the
kernel's ``scan`` (the public :func:`jaxsal.kernel.build`, precomputed
features, 3 chunks of 32 DragonBaby frames at 640x360, N = 256) of each preset
twice in this process, once with each lowering, checks the boxes are bit for
bit the same, and times the two alternating (``--rounds`` rounds, the order
swapped every round; median per frame). XLA flags as the ``jaxsal`` command
sets them (``jaxsal.xla_flags.apply()``) unless ``--xla-default``.

    .venv/bin/python experiments/ab_threefry.py

Writes experiments/results/ab_threefry.{md,json} (``ab_threefry.xla_default.*`` with ``--xla-default``).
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
    ap.add_argument("--presets", default="full,fused,color")
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--xla-default", action="store_true", help="JAX's default XLA flags (no jaxsal.xla_flags.apply())")
    args = ap.parse_args()
    sys.path.insert(0, str(HERE))
    from jaxsal import xla_flags

    if not args.xla_default:
        xla_flags.apply()
    import _scan_ab
    from jax._src.interpreters import mlir
    from jax._src.random import threefry2x32 as tf

    t_all, load0 = time.time(), os.getloadavg()

    @contextlib.contextmanager
    def lowered(rule):
        mlir.register_lowering(tf.threefry2x32_p, rule, platform="cpu")
        try:
            yield
        finally:  # back to JAX's CPU default
            mlir.register_lowering(tf.threefry2x32_p, tf._threefry2x32_cpu_lowering_rule, platform="cpu")

    variants = {"rolled": lambda: lowered(tf._threefry2x32_cpu_lowering_rule),
                "unrolled": lambda: lowered(tf._threefry2x32_lowering_rule)}
    rows = _scan_ab.compare(args.presets.split(","), variants, args.rounds)
    _scan_ab.report("ab_threefry.xla_default" if args.xla_default else "ab_threefry",
                    "# threefry2x32 rolled (JAX's CPU lowering) against unrolled (`xla_flags.unroll_threefry`)",
                    "ab_threefry.py", args.xla_default, "each lowering", {"rolled": "rolled", "unrolled": "unrolled"},
                    rows, args.rounds, t_all, load0)


if __name__ == "__main__":
    main()
