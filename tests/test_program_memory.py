"""jaxsal.program_memory: dropping compiled programs before the process runs out of memory mappings."""

import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsal import params as params_mod
from jaxsal import presets, program_memory, runner, sweep, synthetic, tracker
from jaxsal.sweep import count_compilations


@pytest.fixture(autouse=True)
def fresh(monkeypatch):
    monkeypatch.setattr(program_memory, "FRACTION", 0.5)  # the library's (conftest raises it for the suite)
    program_memory._reset_for_tests()
    yield
    program_memory._reset_for_tests()


def _compile_something():
    jax.jit(lambda x: x * 3 + 1)(jnp.float32(np.random.default_rng().random()))  # a new function: one compile


def _near_limit(monkeypatch, count=1000, limit=1500):
    monkeypatch.setattr(program_memory, "map_count", lambda: count)
    monkeypatch.setattr(program_memory, "map_limit", lambda: limit)


def test_a_fresh_process_is_far_below_its_limit_and_keeps_its_programs():
    # In a fresh process (this worker may hold tens of thousands of mappings after the tests before it:
    # 35,034 in one CI run).
    if program_memory.map_count() is None or program_memory.map_limit() is None:
        pytest.skip("no /proc here")
    code = ("import jax, jax.numpy as jnp\n"
            "from jaxsal import program_memory as m\n"
            "jax.jit(lambda x: x + 1)(jnp.float32(1))\n"
            "count, limit = m.map_count(), m.map_limit()\n"
            "print(count is not None and limit is not None and 0 < count < m.FRACTION * limit, m.relieve(), m.releases())\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.split() == ["True", "False", "0"], out.stdout + out.stderr


def test_near_the_limit_drops_jit_caches_and_holders(monkeypatch):
    f = jax.jit(lambda x: x + 1)
    f(jnp.float32(1))
    assert f._cache_size() == 1

    class Holder:
        released = 0

        def release(self):
            self.released += 1

    h = Holder()
    program_memory.register(h)
    _near_limit(monkeypatch)
    before = program_memory.releases()
    assert program_memory.relieve() is True
    assert program_memory.releases() == before + 1
    assert f._cache_size() == 0
    assert h.released == 1
    assert float(f(jnp.float32(1))) == 2.0  # built again on its next call


def test_no_compile_since_last_check_reads_nothing(monkeypatch):
    _compile_something()
    assert program_memory.relieve() is False  # consumes the compile count

    def boom():
        raise AssertionError("read /proc although nothing was compiled")

    monkeypatch.setattr(program_memory, "map_count", boom)
    monkeypatch.setattr(program_memory, "map_limit", boom)
    assert program_memory.relieve() is False


def test_without_proc_nothing_happens(monkeypatch):
    monkeypatch.setattr(program_memory, "map_count", lambda: None)
    monkeypatch.setattr(program_memory, "map_limit", lambda: 1)
    _compile_something()
    assert program_memory.relieve() is False
    monkeypatch.setattr(program_memory, "map_count", lambda: 1000)
    monkeypatch.setattr(program_memory, "map_limit", lambda: None)
    _compile_something()
    assert program_memory.relieve() is False


def test_fraction_one_turns_drops_off(monkeypatch):
    monkeypatch.setattr(program_memory, "FRACTION", 1.0)
    _near_limit(monkeypatch, count=1499, limit=1500)
    _compile_something()
    assert program_memory.relieve() is False


def test_holding_defers_the_drop(monkeypatch):
    _near_limit(monkeypatch)
    _compile_something()
    with program_memory.holding():
        assert program_memory.relieve() is False
    assert program_memory.relieve() is True  # the check that was due


def test_run_sequence_drops_before_its_warm_up_not_before_its_timed_run(monkeypatch):
    clip = synthetic.synthetic_clip(n_frames=10, height=48, width=64)
    cfg, prm = presets.preset("color", n_particles=16, chunk=4)
    _compile_something()
    _near_limit(monkeypatch)  # stays "near the limit" through the run: every due check would drop
    before = program_memory.releases()
    res = runner.run_sequence(jax.random.key(0), cfg, prm, clip.frames, clip.boxes[0])
    assert program_memory.releases() == before + 1
    assert res.compile_seconds > 0  # the warm-up compiled; the timed run did not


def test_floor_keeps_programs_in_use_from_being_dropped_on_every_call(monkeypatch):
    # After a drop that leaves 900 of 1500 mappings held (by programs still referenced), the next
    # drop waits for 900 + FRACTION * 600 = 1200, not for FRACTION * 1500 = 750.
    program_memory._reset_for_tests(floor=900)
    _near_limit(monkeypatch, count=1100)
    _compile_something()
    assert program_memory.relieve() is False
    _near_limit(monkeypatch, count=1250)
    _compile_something()
    assert program_memory.relieve() is True


def test_track_after_a_drop_gives_the_same_boxes(monkeypatch):
    clip = synthetic.synthetic_clip(n_frames=6, height=48, width=64)
    cfg, prm = presets.preset("color", n_particles=16, chunk=4)
    _, a = tracker.track(jax.random.key(0), cfg, prm, clip.frames, clip.boxes[0])
    _compile_something()
    before = program_memory.releases()
    _near_limit(monkeypatch)
    with count_compilations() as c:
        _, b = tracker.track(jax.random.key(0), cfg, prm, clip.frames, clip.boxes[0])  # drops, then compiles again
    assert program_memory.releases() == before + 1
    assert c["compiles"] > 0
    np.testing.assert_array_equal(np.asarray(a.box), np.asarray(b.box))


def test_sweep_programs_are_released_and_rebuilt(monkeypatch):
    clip = synthetic.synthetic_clip(n_frames=6, height=48, width=64)
    cfg, _ = presets.preset("color", n_particles=16, chunk=4)
    batch = params_mod.stack_params([{"lam": 10.0}, {"lam": 25.0}])
    programs = sweep.Programs()
    a = sweep.sweep_sequence(jax.random.key(0), cfg, batch, clip.frames, clip.boxes[0], block=2, programs=programs)
    built = programs.stats.programs
    assert len(programs) == built > 0
    _compile_something()
    _near_limit(monkeypatch)
    assert program_memory.relieve() is True
    assert len(programs) == 0
    monkeypatch.undo()
    b = sweep.sweep_sequence(jax.random.key(0), cfg, batch, clip.frames, clip.boxes[0], block=2, programs=programs)
    assert programs.stats.programs == 2 * built  # every program built again
    np.testing.assert_array_equal(a, b)
