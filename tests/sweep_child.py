"""Child process for the sharding tests: runs a small sweep and saves the boxes.

Usage: python sweep_child.py OUT.npy [--devices D] [--coordinator HOST:PORT --processes N --process-id I]

``--devices`` forces ``D`` CPU devices in this process (set before JAX starts);
with ``--coordinator`` the process joins a ``jax.distributed`` job with gloo
CPU collectives, and the mesh spans every process's devices.
"""

import argparse
import os
import sys

ap = argparse.ArgumentParser()
ap.add_argument("out")
ap.add_argument("--devices", type=int, default=1)
ap.add_argument("--coordinator")
ap.add_argument("--processes", type=int, default=1)
ap.add_argument("--process-id", type=int, default=0)
ap.add_argument("--also-single", help="also run on a one-device mesh and save those boxes here")
ap.add_argument("--also-two", help="also run on a two-device mesh and save those boxes here")
ap.add_argument("--fail-process", type=int, help="run evaluate_params with a loader that fails on this process")
args = ap.parse_args()
os.environ["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={args.devices}"

import jax  # noqa: E402 - after XLA_FLAGS

if args.coordinator:
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(args.coordinator, num_processes=args.processes, process_id=args.process_id)

import numpy as np  # noqa: E402 - after XLA_FLAGS

from jaxsal import sweep  # noqa: E402 - after XLA_FLAGS
from jaxsal.params import stack_params  # noqa: E402 - after XLA_FLAGS
from jaxsal.presets import preset  # noqa: E402 - after XLA_FLAGS
from jaxsal.synthetic import synthetic_clip  # noqa: E402 - after XLA_FLAGS

clip = synthetic_clip(seed=3, n_frames=10, height=48, width=64, occlusion=None)
# The default tracker (its correlation template included), small.
cfg, base = preset("full", n_particles=16, chunk=4, grid=10, saliency_grid=8, long_side=32, cf_size=16)
rows = [{"lam": v, "sigma_pos": s} for v in (8.0, 17.5, 30.0) for s in (0.1, 0.25)] + [{"pft_sigma": 2.0}, {"pft_sigma": 2.0, "lam": 5.0}]


def run(mesh):
    return sweep.sweep_sequence(jax.random.key(5), cfg, stack_params(rows, base), clip.frames, clip.boxes[0], mesh=mesh, block=3)


if args.fail_process is not None:
    from jaxsal.datasets import DataError, Sequence

    def load(seq):
        if jax.process_index() == args.fail_process:
            raise DataError(f"{seq.name}: frame 3 cannot be decoded (on this host only)")
        return clip.frames

    seqs = [Sequence("clip", None, None, clip.boxes, (), clip.boxes[0], len(clip.frames))]
    try:
        sweep.evaluate_params(jax.random.key(5), cfg, stack_params(rows, base), seqs, load_frames=load, block=3)
    except DataError as exc:
        print(f"DataError: {exc}", flush=True)
        sys.exit(2)
    sys.exit(0)

mesh = sweep.config_mesh()
boxes = run(mesh)
print(f"process {jax.process_index()}/{jax.process_count()}: {mesh.devices.size} devices in the mesh", file=sys.stderr)
if jax.process_index() == 0:
    np.save(args.out, boxes)
if args.also_single:
    np.save(args.also_single, run(sweep.config_mesh(jax.devices()[:1])))
if args.also_two:
    np.save(args.also_two, run(sweep.config_mesh(jax.devices()[:2])))
