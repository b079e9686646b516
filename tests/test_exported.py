"""The store of exported programs (jaxsal.exported): the same results, read back by a new process."""

import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsal import exported, kernel, presets, tracker
from jaxsal.synthetic import synthetic_clip


def _scaled(k, x):
    return k * jnp.sin(x)


@pytest.fixture
def store(tmp_path):
    assert exported.enable(tmp_path / "exported")
    yield tmp_path / "exported"
    exported.disable()


def test_a_stored_function_is_its_jit_and_writes_one_entry_per_signature(store):
    f = exported.stored(_scaled, static_argnums=(0,))
    x = jnp.linspace(0.0, 1.0, 5)
    assert np.array_equal(f(2.0, x), jax.jit(_scaled, static_argnums=0)(2.0, x))
    assert len(list(exported.entries())) == 1
    f(2.0, x + 1)  # the same signature: no new entry
    assert len(list(exported.entries())) == 1
    f(3.0, x)  # another static value
    f(2.0, x[:3])  # another shape
    f(2.0, x.astype(jnp.float16))  # another dtype
    assert len(list(exported.entries())) == 4


def test_an_entry_that_cannot_be_read_is_exported_again(store):
    x = jnp.arange(4.0)
    want = exported.stored(_scaled, static_argnums=(0,))(2.0, x)
    (entry,) = exported.entries()
    entry.write_bytes(b"not an exported program")
    again = exported.stored(_scaled, static_argnums=(0,))  # a new jit: it traces, reads, fails, exports
    assert np.array_equal(again(2.0, x), want)
    assert entry.stat().st_size > 100
    fresh = exported.stored(_scaled, static_argnums=(0,))  # and the rewritten entry reads back
    assert np.array_equal(fresh(2.0, x), want)


def test_the_store_keeps_the_most_recently_used_entries(store, monkeypatch):
    monkeypatch.setattr(exported, "MAX_ENTRIES", 2)
    f = exported.stored(_scaled, static_argnums=(0,))
    for n in (1, 2, 3):
        f(1.0, jnp.zeros(n))
    assert len(list(exported.entries())) == 2


def test_off_or_without_flatbuffers_it_is_plain_jit(tmp_path, monkeypatch):
    exported.disable()
    f = exported.stored(_scaled, static_argnums=(0,))
    f(2.0, jnp.ones(3))
    assert exported.directory() is None and list(exported.entries()) == []
    monkeypatch.setattr(exported, "available", lambda: False)
    assert not exported.enable(tmp_path)
    assert exported.directory() is None
    with pytest.raises(ValueError, match="leading positions"):
        exported.stored(_scaled, static_argnums=(1,))


def test_track_through_the_store_gives_the_same_boxes_and_compiles_each_program_once(store):
    from jaxsal.sweep.programs import count_compilations

    clip = synthetic_clip(seed=5, n_frames=70, height=48, width=64, occlusion=None)  # 3 chunks
    exported.disable()
    config, params = presets.preset("color", n_particles=24)  # a config no other test uses
    _, plain = tracker.track(jax.random.key(3), config, params, clip.frames, clip.boxes[0])
    exported.enable(store)
    _, via = tracker.track(jax.random.key(3), config, params, clip.frames, clip.boxes[0])
    assert np.array_equal(np.asarray(via.box), np.asarray(plain.box))
    assert np.array_equal(np.asarray(via.confidence), np.asarray(plain.confidence))
    assert len(list(exported.entries())) == 2  # init (on frame 0 of a chunk's features) and the chunk scan
    # Another new config through the store: its chunk features, init and scan programs are built once
    # each (frame 0's features come from the chunks' program, called with a prev placed as init's
    # output is: an exported program's call commits its outputs to the device).
    config, params = presets.preset("color", n_particles=25)
    with count_compilations() as n:
        tracker.track(jax.random.key(3), config, params, clip.frames, clip.boxes[0])
    assert n["compiles"] == 3


_CHILD = textwrap.dedent("""
    import hashlib, sys
    import jax, numpy as np
    from jax import export
    from jaxsal import exported, kernel, presets, tracker
    from jaxsal.synthetic import synthetic_clip
    exports = []
    real = export.export
    export.export = lambda *a, **k: (exports.append(1), real(*a, **k))[1]
    exported.enable(sys.argv[1])
    config, params = presets.preset("color", n_particles=16)
    clip = synthetic_clip(seed=1, n_frames=40, height=int(sys.argv[2]), width=int(sys.argv[3]), occlusion=None)
    _, info = tracker.track(jax.random.key(0), config, params, clip.frames, clip.boxes[0])
    print(len(exports), hashlib.sha1(np.asarray(info.box).tobytes()).hexdigest())
""")


def test_a_new_process_reads_the_programs_for_a_new_size_on_the_same_canvas(tmp_path):
    env = dict(os.environ, JAX_PLATFORMS="cpu")

    def child(h, w):
        p = subprocess.run([sys.executable, "-c", _CHILD, str(tmp_path / "store"), str(h), str(w)], env=env,
                           capture_output=True, text=True, timeout=600)
        assert p.returncode == 0, p.stderr[-3000:]
        n, sha = p.stdout.split()
        return int(n), sha

    first, boxes = child(48, 64)
    assert first == 2  # init and the scan, exported and written
    again, same = child(48, 64)
    assert (again, same) == (0, boxes)  # read back: nothing exported, the same boxes
    config, _ = presets.preset("color", n_particles=16)
    assert kernel.canvas(config, (46, 62)) == kernel.canvas(config, (48, 64))
    nearby, _ = child(46, 62)  # another frame size on the same canvas: its programs read back too
    assert nearby == 0


def test_the_opencv_tracker_through_the_store_gives_the_same_boxes_and_builds_each_program_once(store):
    from jaxsal import Tracker
    from jaxsal.sweep.programs import count_compilations

    clip = synthetic_clip(seed=4, n_frames=8, height=48, width=64, occlusion=None)
    bgr = [np.ascontiguousarray(f[..., ::-1]) for f in clip.frames]
    x, y, w, h = clip.boxes[0]
    box = (x - 1, y - 1, w, h)

    def run(**over):
        t = Tracker("color", **over)
        t.init(bgr[0], box)
        return [t.update(f)[1] for f in bgr[1:]]

    exported.disable()
    plain = run(n_particles=20)  # a config no other test uses
    exported.enable(store)
    assert run(n_particles=20) == plain
    assert len(list(exported.entries())) == 2  # init and step
    with count_compilations() as n:  # a new config: features, init and step built once each
        run(n_particles=21)
    assert n["compiles"] == 3 + 1  # and the motion reference's intensity program (frame size, not config)


def test_what_cannot_be_stored_runs_unstored(store):
    import dataclasses

    @jax.tree_util.register_dataclass
    @dataclasses.dataclass
    class Pair:  # a pytree node the serialisation cannot name
        a: jax.Array
        b: jax.Array

    def pair(k, x):
        return Pair(k * x, x + 1)

    out = exported.stored(pair, static_argnums=(0,))(2.0, jnp.ones(3))
    assert np.array_equal(out.a, 2 * np.ones(3)) and np.array_equal(out.b, 2 * np.ones(3))
    assert list(exported.entries()) == []

    def broken(k, x):
        return x @ jnp.ones((k,))  # a shape error of the function itself comes out as it is

    with pytest.raises(TypeError, match="dot_general"):
        exported.stored(broken, static_argnums=(0,))(2, jnp.ones(3))

