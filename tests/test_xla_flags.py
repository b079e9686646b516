"""jaxsal.xla_flags: the small-loop bound is added only where the caller set no backend options,
the console script applies it, and the tracker's boxes are bit for bit the same with it."""

import json
import os
import subprocess
import sys

import jax
import numpy as np
import pytest

from jaxsal import xla_flags
from jaxsal.config import TrackerConfig
from jaxsal.params import TrackerParams
from jaxsal.synthetic import synthetic_clip
from jaxsal.tracker import track

# test_tracker.py's config and clip: the in-process program is compiled there already
CFG = TrackerConfig(n_particles=32, chunk=4, grid=12, saliency_grid=8, long_side=40)

# A child's tracker run: CFG on the clip below, its boxes in `info` (the children's own lines print them).
TRACK = """
import json, sys
import jax, numpy as np
from jaxsal.config import TrackerConfig
from jaxsal.params import TrackerParams
from jaxsal.synthetic import synthetic_clip
from jaxsal.tracker import track
clip = synthetic_clip(seed=3, n_frames=11, height=48, width=64, occlusion=None)
cfg = TrackerConfig(n_particles=32, chunk=4, grid=12, saliency_grid=8, long_side=40)
_, info = track(jax.random.key(0), cfg, TrackerParams(), clip.frames, clip.boxes[0])
"""
CHILD = TRACK + """
print(json.dumps({"flags": __import__("os").environ.get("XLA_FLAGS", ""), "box": np.asarray(info.box).tolist()}))
"""


def _track_here():
    """TRACK's run in this process (whose XLA settings are JAX's defaults)."""
    clip = synthetic_clip(seed=3, n_frames=11, height=48, width=64, occlusion=None)
    return track(jax.random.key(0), CFG, TrackerParams(), clip.frames, clip.boxes[0])[1]


def test_apply_adds_once_and_keeps_the_callers_backend_options():
    env = {}
    assert xla_flags.apply(env) and env["XLA_FLAGS"] == xla_flags.SMALL_LOOPS
    assert not xla_flags.apply(env) and env["XLA_FLAGS"] == xla_flags.SMALL_LOOPS
    env = {"XLA_FLAGS": "--xla_force_host_platform_device_count=4"}
    assert xla_flags.apply(env)
    assert env["XLA_FLAGS"] == f"--xla_force_host_platform_device_count=4 {xla_flags.SMALL_LOOPS}"
    mine = {"XLA_FLAGS": "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=0"}
    assert not xla_flags.apply(mine)
    assert mine["XLA_FLAGS"] == "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=0"


def test_the_console_script_applies_it_and_boxes_are_unchanged():
    # In a fresh process the flag is read when JAX starts its backend; this process's JAX may run
    # with either setting (the suite does not set it), so compare against the child that has it.
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    xla_flags.apply(env)
    out = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    child = json.loads(out.stdout.strip().splitlines()[-1])
    assert xla_flags.SMALL_LOOPS in child["flags"]
    assert "xla_backend_extra_options" not in os.environ.get("XLA_FLAGS", "")  # this process runs the defaults
    info = _track_here()
    np.testing.assert_array_equal(np.asarray(child["box"], np.float32), np.asarray(info.box))
    # the console script (argv None) adds it; main(argv) from a program does not touch the environment
    code = ("import os, sys; sys.argv = ['jaxsal', '--version']\n"
            "from jaxsal.cli import main\n"
            "try:\n    main()\nexcept SystemExit:\n    pass\n"
            "print('FLAGS=' + os.environ.get('XLA_FLAGS', ''))")
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert f"FLAGS={xla_flags.SMALL_LOOPS}" in out.stdout


def test_host_devices_respects_the_callers_count():
    env = {"XLA_FLAGS": xla_flags.SMALL_LOOPS}
    assert xla_flags.host_devices(env, count=3)
    assert env["XLA_FLAGS"] == f"{xla_flags.SMALL_LOOPS} --xla_force_host_platform_device_count=3"
    assert not xla_flags.host_devices(env, count=8) and env["XLA_FLAGS"].endswith("=3")
    one = {}
    assert not xla_flags.host_devices(one, count=1) and "XLA_FLAGS" not in one
    jax_env = {"JAX_NUM_CPU_DEVICES": "4"}  # JAX's own variable wins over the flag: leave it alone
    assert not xla_flags.host_devices(jax_env, count=2) and "XLA_FLAGS" not in jax_env
    for bad in (0, -1):
        with pytest.raises(ValueError, match="positive"):
            xla_flags.host_devices({}, count=bad)
    with pytest.raises(TypeError):
        xla_flags.host_devices({}, count=2.5)
    assert xla_flags.host_device_count() >= 1


SWEEP = """[sweep]
mode = "color"
particles = 16
batch = {batch}

[params]
lam = [10.0, 12.0, 14.0, 16.0]
"""


def _console_flags(tmp_path, *argv):
    """XLA_FLAGS and JAX's device count after the console script ran ``jaxsal ARGV`` in ``tmp_path``
    (each ARGV here fails on its missing dataset or file, before JAX starts; the child's cache is its own)."""
    code = (f"import os, sys; sys.argv = ['jaxsal', *{list(argv)!r}]\n"
            "from jaxsal.cli import main\n"
            "try:\n    main()\nexcept SystemExit:\n    pass\n"
            "import jax\n"
            "print('FLAGS=' + os.environ.get('XLA_FLAGS', ''))\n"
            "print('DEVICES=' + str(jax.device_count()))")
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_NUM_CPU_DEVICES")}
    env["JAXSAL_CACHE"] = str(tmp_path / "cache")
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    lines = dict(line.split("=", 1) for line in out.stdout.splitlines() if line.startswith(("FLAGS=", "DEVICES=")))
    return lines["FLAGS"], int(lines["DEVICES"])


def test_sweep_takes_a_cpu_device_per_core_that_it_can_fill(tmp_path):
    """4 settings: with batch 1 up to 4 devices have a block each (capped at the cores); with batch 4
    one block, one device (a second would compute only padding). Not for one tracker, nor tune (its
    per-device program depends on the device count), nor a --distributed job (its layout is the caller's).
    On a one-core machine every case is one device."""
    cores = xla_flags.host_device_count()
    missing = str(tmp_path / "missing")
    for batch, want in ((1, min(cores, 4)), (4, 1)):
        grid = tmp_path / f"b{batch}.toml"
        grid.write_text(SWEEP.format(batch=batch))
        flags, devices = _console_flags(tmp_path, "sweep", missing, "--grid", str(grid))
        assert xla_flags.SMALL_LOOPS in flags
        assert (f"--xla_force_host_platform_device_count={want}" in flags) == (want > 1), flags
        assert devices == want, (batch, flags)
    grid = tmp_path / "b1.toml"
    for argv in (("track", missing), ("tune", missing, "--params", "lam", "--out", str(tmp_path / "t")),
                 ("sweep", missing, "--grid", str(grid), "--distributed")):
        flags, devices = _console_flags(tmp_path, *argv)
        assert "xla_force_host_platform_device_count" not in flags and devices == 1, argv


UNROLL_CHILD = """
import jax, numpy as np
from jaxsal import xla_flags
f = lambda k: jax.random.normal(k, (1000,))
rolled = jax.jit(f).lower(jax.random.key(1)).as_text()
a = np.asarray(jax.jit(f)(jax.random.key(1)))
done = xla_flags.unroll_threefry()
g = lambda k: jax.random.normal(k, (1000,))  # another function: lowered anew
unrolled = jax.jit(g).lower(jax.random.key(1)).as_text()
b = np.asarray(jax.jit(g)(jax.random.key(1)))
""" + TRACK + """
print(json.dumps({"done": done, "loop_before": "stablehlo.while" in rolled, "loop_after": "stablehlo.while" in unrolled,
                  "same_draws": bool(np.array_equal(a, b)), "box": np.asarray(info.box).tolist()}))
"""


def test_unrolled_threefry_lowers_without_the_loop_and_keeps_every_bit():
    # In a child: the registration is process-wide. This process lowers threefry rolled (JAX's default).
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    out = subprocess.run([sys.executable, "-c", UNROLL_CHILD], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    child = json.loads(out.stdout.strip().splitlines()[-1])
    assert child["done"] and child["loop_before"] and not child["loop_after"]
    assert child["same_draws"]
    info = _track_here()
    np.testing.assert_array_equal(np.asarray(child["box"], np.float32), np.asarray(info.box))


def test_unroll_threefry_is_a_no_op_where_jax_lacks_the_internals(monkeypatch):
    import jax._src.random.threefry2x32 as tf

    monkeypatch.delattr(tf, "_threefry2x32_lowering_rule")
    assert xla_flags.unroll_threefry() is False


def test_threefry_unrolled_says_whether_the_lowering_was_registered():
    # in a subprocess: registering the unrolled lowering is process-wide (jaxsal.exported keys entries by it)
    code = ("from jaxsal import xla_flags; a = xla_flags.threefry_unrolled(); "
            "xla_flags.unroll_threefry(); print(a, xla_flags.threefry_unrolled())")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, JAX_PLATFORMS="cpu"))
    assert p.stdout.split() == ["False", "True"], p.stderr[-2000:]
