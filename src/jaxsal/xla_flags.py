"""XLA:CPU settings that make jaxsal's programs faster (one of them changes round-off, see below).

XLA's CPU backend runs a while loop's body one kernel launch per operation
per trip unless the body moves less than ``xla_cpu_small_while_loop_byte_threshold``
bytes (default 1 KiB), in which case the whole loop is one compiled kernel.
jaxsal's step has several small loops inside each frame (the ASVM's SMO
updates, the rolled threefry loops of the particle noise, binary searches),
each a few dozen launches per trip. Raising the bound to 64 KiB runs them as
one kernel each while the frame loop itself (megabytes per trip) stays
launch by launch with XLA's intra-op threads. Measured on 2 EPYC cores,
``full`` at N = 256 on 640x360 frames, runs alternating with and without:
``jaxsal.Tracker.update`` ~10 % less CPU per call (p50 4.07-4.95 against
4.67-5.34 ms in eight short runs; bench_latency.md: 5.87 / 4.24 against
5.10 / 5.13 ms), chunked ``track`` between 5 % slower and 16 % faster
(bench_tracker.md 205 against 214 FPS; a synthetic clip 167-185 against
140-166 FPS): a small gain at best on this machine's noise. The boxes are
bit for bit the same for the modes without the ASVM (``fused``, on DragonBaby
and Couple, 120 frames) and on the test suite's small clip, but **not for
``full``**: there the hoisted loops round differently (the first difference
3e-5 px at frame 19 of Couple and 31 of DragonBaby, which a particle filter
then grows into another track, as another seed would). Its accuracy effect,
``full`` on all 19 targets with six seeds (experiments/ab_accuracy.py,
ab_accuracy_small_loops.md): mean AUC 0.5334 with it, 0.5344 without (-0.0011,
within issue 15's 0.005; the two three-seed halves -0.011 and +0.009). A larger bound, 1 MiB, was slower than the default.

**The random numbers' hash.** JAX lowers ``threefry2x32`` on the CPU as a
rolled loop; :func:`unroll_threefry` registers JAX's unrolled lowering for
the CPU instead: the same bits, fewer launches (the ``full`` scan ~5-9 %
faster a frame with the small-loop bound). The ``jaxsal`` command does both.

The setting is process-wide and read once, when JAX starts its CPU backend
(the first computation), so a library cannot set it for its caller: the
``jaxsal`` command applies it at start (unless ``XLA_FLAGS`` already sets
backend options); in your own program call :func:`apply` before the first
JAX computation, or export the flag::

    export XLA_FLAGS=--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=65536

**CPU devices for sweeps.** A sweep shards its settings over the devices of
a mesh (:func:`jaxsal.sweep.config_mesh`) in fixed blocks per device, so its
boxes are bit for bit the same on any number of devices. On a CPU, JAX makes
one device unless ``--xla_force_host_platform_device_count`` asks for more;
with one device per core each core runs its own block of settings, which
used 2 EPYC cores better than one device with XLA's intra-op threads:
``full`` at P = 64 on Couple (one full block per device), 2 devices 389 and
422 configuration-frames/s against 289 and 305 with one in two alternating
pairs, 550 against 437 in experiments/results/bench_sweep.md (4 devices:
385, 393; 593). :func:`host_devices` adds the flag. ``jaxsal sweep`` applies
it at start with at most as many devices as it has blocks of ``batch``
settings to fill (a device without one would compute only padding), not
with ``--distributed`` (the job's layout is the caller's), nor over a device
count that ``XLA_FLAGS`` or ``JAX_NUM_CPU_DEVICES`` sets. ``jaxsal tune``
does not: its starts are split over the devices in blocks of ``starts /
devices``, so another device count compiles another program, the same only
up to round-off. :func:`host_device_count` counts the CPUs this process may
run on, logical ones included (SMT siblings; a container's CPU quota is not
seen).

Example:
    >>> from jaxsal import xla_flags
    >>> env = {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    >>> xla_flags.apply(env), env["XLA_FLAGS"].split()[-1] == xla_flags.SMALL_LOOPS
    (True, True)
    >>> xla_flags.apply(env)  # already there: nothing added
    False
"""

from __future__ import annotations

import operator
import os
from collections.abc import MutableMapping

__all__ = ["SMALL_LOOP_BYTES", "SMALL_LOOPS", "apply", "small_loops", "HOST_DEVICES", "host_device_count", "host_devices",
           "unroll_threefry", "threefry_unrolled"]

SMALL_LOOP_BYTES = 65536


def small_loops(threshold: int = SMALL_LOOP_BYTES) -> str:
    """The ``XLA_FLAGS`` entry that sets XLA:CPU's small-while-loop bound to ``threshold`` bytes."""
    return f"--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold={int(threshold)}"


SMALL_LOOPS = small_loops()


def apply(environ: MutableMapping[str, str] | None = None, *, threshold: int = SMALL_LOOP_BYTES) -> bool:
    """Add :func:`small_loops` ``(threshold)`` to ``XLA_FLAGS`` in ``environ`` (default ``os.environ``).

    Nothing is added if ``XLA_FLAGS`` already sets ``xla_backend_extra_options``
    (a second occurrence would replace the caller's). It takes effect only if
    JAX has not started its CPU backend yet. ``threshold``: 64 KiB suits the
    tracker; the ASVM's streamed fits, all loops, gain most from 10**9
    (``experiments/svm_tables.py``).

    Returns:
        True if the flag was added.
    """
    env = os.environ if environ is None else environ
    flags = env.get("XLA_FLAGS", "")
    if "xla_backend_extra_options" in flags:
        return False
    env["XLA_FLAGS"] = f"{flags} {small_loops(threshold)}".strip()
    return True


HOST_DEVICES = "xla_force_host_platform_device_count"


def host_device_count() -> int:
    """The cores this process may run on (its CPU affinity where the OS tells it, else ``os.cpu_count()``)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def host_devices(environ: MutableMapping[str, str] | None = None, *, count: int | None = None) -> bool:
    """Ask JAX's CPU backend for ``count`` devices (default :func:`host_device_count`) in ``XLA_FLAGS``.

    Nothing is added if ``XLA_FLAGS`` (or ``JAX_NUM_CPU_DEVICES``) sets a device count already or
    ``count`` is 1. Like :func:`apply`, it takes effect only if JAX has not started its CPU backend
    yet; it does not change how many devices an accelerator backend has.

    Returns:
        True if the flag was added.

    Example:
        >>> from jaxsal import xla_flags
        >>> env = {}
        >>> xla_flags.host_devices(env, count=4), env["XLA_FLAGS"]
        (True, '--xla_force_host_platform_device_count=4')
        >>> xla_flags.host_devices(env, count=2), env["XLA_FLAGS"]  # the caller's count stays
        (False, '--xla_force_host_platform_device_count=4')
    """
    env = os.environ if environ is None else environ
    flags = env.get("XLA_FLAGS", "")
    n = host_device_count() if count is None else operator.index(count)
    if n < 1:
        raise ValueError(f"count must be a positive integer, got {count!r}")
    if HOST_DEVICES in flags or env.get("JAX_NUM_CPU_DEVICES") or n == 1:
        return False
    env["XLA_FLAGS"] = f"{flags} --{HOST_DEVICES}={n}".strip()
    return True


def unroll_threefry() -> bool:
    """Lower JAX's ``threefry2x32`` on the CPU as one straight-line computation: the same random bits.

    On the CPU JAX emits the hash's 5 rounds as a rolled ``while`` loop (to keep
    programs small), which XLA:CPU runs trip by trip; the tracker draws its
    particle noise, resampling and ASVM samples with it every frame. Registering
    JAX's own unrolled lowering (the one it uses on other platforms) for the CPU
    computes the same bits with fewer kernel launches: the ``full`` scan at N = 256
    on 640x360 frames ~5-9 % faster per frame with :func:`apply`'s small-loop bound,
    1-12 % without (in-process, alternating; boxes bit for bit the same), compile
    time unchanged. It changes how every later JAX program of this process lowers
    the primitive (not what it computes), so like :func:`apply` it is the caller's
    choice: the ``jaxsal`` command makes it at start. It uses JAX internals
    (``jax._src.random.threefry2x32``); where they are missing nothing is changed.

    Returns:
        True if the lowering was registered.
    """
    try:
        from jax._src.interpreters import mlir
        from jax._src.random import threefry2x32 as _tf

        prim, rule = _tf.threefry2x32_p, _tf._threefry2x32_lowering_rule
    except (ImportError, AttributeError):
        return False
    mlir.register_lowering(prim, rule, platform="cpu")
    return True


def threefry_unrolled() -> bool:
    """Whether :func:`unroll_threefry` changed how this process lowers ``threefry2x32`` on the CPU
    (what a lowered program depends on: :mod:`jaxsal.exported` keys its entries by it)."""
    try:
        from jax._src.interpreters import mlir
        from jax._src.random import threefry2x32 as _tf
    except (ImportError, AttributeError):
        return False
    entry = getattr(mlir, "_platform_specific_lowerings", {}).get("cpu", {}).get(_tf.threefry2x32_p)
    rule = getattr(entry, "rule", entry)  # a LoweringRuleEntry (JAX 0.10) or the rule itself
    return rule is not None and rule is getattr(_tf, "_threefry2x32_lowering_rule", None)
