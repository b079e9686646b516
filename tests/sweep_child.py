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
args = ap.parse_args()
os.environ["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={args.devices}"

import jax

if args.coordinator:
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(args.coordinator, num_processes=args.processes, process_id=args.process_id)

import numpy as np

from jaxsal import sweep
from jaxsal.config import config_for
from jaxsal.synthetic import synthetic_clip

clip = synthetic_clip(seed=3, n_frames=10, height=48, width=64, occlusion=None)
cfg = config_for("fused", n_particles=16, chunk=4, grid=10, saliency_grid=8, long_side=32)
rows = [{"lam": v, "sigma_pos": s} for v in (8.0, 17.5, 30.0) for s in (0.1, 0.25)] + [{"pft_sigma": 2.0}, {"pft_sigma": 2.0, "lam": 5.0}]


def run(mesh):
    return sweep.sweep_sequence(jax.random.key(5), cfg, sweep.stack_params(rows), clip.frames, clip.boxes[0], mesh=mesh, batch=3)


mesh = sweep.config_mesh()
boxes = run(mesh)
print(f"process {jax.process_index()}/{jax.process_count()}: {mesh.devices.size} devices in the mesh", file=sys.stderr)
if jax.process_index() == 0:
    np.save(args.out, boxes)
if args.also_single:
    np.save(args.also_single, run(sweep.config_mesh(jax.devices()[:1])))
