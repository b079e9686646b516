"""A store of the tracker's programs exported with :mod:`jax.export`, so a new process skips tracing them.

JAX's persistent compilation cache (``$JAXSAL_CACHE/xla``, which the ``jaxsal``
command turns on) keeps compiled XLA programs, but it is keyed by the lowered
program: to find one, every new process first traces and lowers the Python
function again. For ``full``'s ``init`` and chunk ``scan`` that is ~2 s of a
warm run's 4-5 s (the canvases, :func:`jaxsal.kernel.canvas`, already let
frames of nearby sizes share the compiled programs). This module keeps those
programs' StableHLO, serialised by :func:`jax.export.export`, in a folder
(:func:`enable`; the ``jaxsal`` command uses ``$JAXSAL_CACHE/xla/exported``): a
process that finds a program there deserialises it and lowers only a call to
it (~0.2 s), and the compilation cache then finds its compiled form.

:func:`stored` wraps a function the way ``jax.jit(fn, static_argnums=...)``
does; the store is consulted when that jit traces, so calls after the first
cost what a jitted call costs. Whether the store is on or off, the program
computes the same values bit for bit (the exported module is the program
``jax.jit`` would lower; tests/test_exported.py checks the boxes).

An entry's name hashes everything its program depends on: the function, its
static arguments (``repr``), the shapes and dtypes of the others, the source
of every jaxsal module (an edited or upgraded jaxsal never reads an old
entry), JAX's version, the backend and whether :func:`jaxsal.xla_flags.unroll_threefry`
changed how this process lowers the random numbers. The folder keeps the
:data:`MAX_ENTRIES` most recently used entries (~0.1 MiB each for ``full``). An entry
that cannot be read is exported again and replaced. Serialising needs the
``flatbuffers`` package; without it (or with the store off) the functions are
plain ``jax.jit``.

Example:
    >>> import jax.numpy as jnp, tempfile
    >>> from jaxsal import exported
    >>> def scaled(k, x):
    ...     return k * x
    >>> f = exported.stored(scaled, static_argnums=(0,))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     _ = exported.enable(d)
    ...     y = f(2.0, jnp.arange(3.0))
    ...     n = len(list(exported.entries()))
    ...     exported.disable()
    >>> y, n
    (Array([0., 2., 4.], dtype=float32), 1)
"""

from __future__ import annotations

import functools
import hashlib
import os
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import jax

from jaxsal import xla_flags

__all__ = ["MAX_ENTRIES", "SUFFIX", "enable", "disable", "directory", "available", "entries", "like_outputs", "stored"]

MAX_ENTRIES = 64
SUFFIX = ".jaxexport"

_dir: Path | None = None
_registered: set[type] = set()


def available() -> bool:
    """Whether :mod:`jax.export` can serialise here (it needs the ``flatbuffers`` package)."""
    try:
        import flatbuffers  # noqa: F401
    except ImportError:
        return False
    return True


def enable(path: str | os.PathLike) -> bool:
    """Keep exported programs in ``path`` (created when the first is written), for every later trace.

    Returns:
        False (and the store stays off) where serialising is not :func:`available`.
    """
    global _dir
    if not available():
        return False
    _dir = Path(path)
    return True


def disable() -> None:
    """Turn the store off: :func:`stored` functions trace as plain ``jax.jit`` again."""
    global _dir
    _dir = None


def directory() -> Path | None:
    """The store's folder, ``None`` while it is off."""
    return _dir


def like_outputs(x):
    """``x`` placed as a :func:`stored` function's outputs are: committed to the default device while
    the store is on (an exported program's call commits what it returns), as it is otherwise. An
    input that a later call takes from such an output must match it, or that call compiles again."""
    if _dir is None:
        return x
    return jax.device_put(x, jax.config.jax_default_device or jax.local_devices()[0])


def entries() -> Iterator[Path]:
    """The store's entries (none while it is off)."""
    if _dir is None or not _dir.is_dir():
        return iter(())
    return _dir.glob(f"*{SUFFIX}")


@functools.cache
def _source_digest() -> str:
    """A hash of every jaxsal module's source (this package's ``*.py``, in path order)."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        h.update(p.relative_to(root).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def _register_type(t: type) -> None:
    """Register a NamedTuple type for :mod:`jax.export`'s serialisation, by its module and name."""
    from jax import export

    if t in _registered:
        return
    try:
        export.register_namedtuple_serialization(t, serialized_name=f"{t.__module__}.{t.__qualname__}")
    except ValueError:  # registered already (by the user, or under another name): it serialises
        pass
    _registered.add(t)


def _register(tree) -> None:
    """Register every NamedTuple type in ``tree`` (a pytree's nodes) for serialisation."""

    def walk(x):
        if isinstance(x, tuple) and hasattr(type(x), "_fields"):
            _register_type(type(x))
        if isinstance(x, (tuple, list)):
            for v in x:
                walk(v)
        elif isinstance(x, dict):
            for v in x.values():
                walk(v)

    walk(tree)


def _state_types() -> list:
    """The tracker's state types, registered before an entry is read (its output tree names them)."""
    from jaxsal import correlation, scale_filter, state, svm
    from jaxsal.params import TrackerParams

    return [state.TrackerState, state.Features, state.Models, state.Info, correlation.Template,
            scale_filter.ScaleFilter, svm.SVMState, TrackerParams]


def _entry_name(fn: Callable, statics: tuple, avals) -> str:
    leaves, tree = jax.tree_util.tree_flatten(avals)
    h = hashlib.sha256()
    for part in (f"{fn.__module__}.{fn.__qualname__}", repr(statics), str(tree),
                 repr([(a.shape, str(a.dtype), bool(getattr(a, "weak_type", False))) for a in leaves]),
                 _source_digest(), jax.__version__, jax.default_backend(), str(xla_flags.threefry_unrolled()),
                 str(jax.config.jax_enable_x64)):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()[:40]


def _prune(folder: Path, keep: int) -> None:
    """Remove all but the ``keep`` most recently used entries (by modification time, which a read refreshes)."""
    found = []
    for p in folder.glob(f"*{SUFFIX}"):
        try:
            found.append((p.stat().st_mtime_ns, p))
        except OSError:
            continue
    for _, p in sorted(found, reverse=True)[keep:]:
        p.unlink(missing_ok=True)


def _read(path: Path):
    from jax import export

    try:
        data = path.read_bytes()
    except OSError:
        return None
    for t in _state_types():
        _register_type(t)
    try:
        exp = export.deserialize(bytearray(data))
    except Exception:  # noqa: BLE001 - a truncated or foreign file: export it again
        return None
    try:
        os.utime(path)
    except OSError:
        pass
    return exp


def _write(path: Path, exp) -> None:
    from jaxsal.io import DataError, atomic_output

    try:
        data = exp.serialize(vjp_order=0)
    except Exception:  # noqa: BLE001 - e.g. a pytree node it cannot name: the program runs, unstored
        return
    try:
        with atomic_output(path) as tmp:
            tmp.write_bytes(data)
        _prune(path.parent, MAX_ENTRIES)
    except (DataError, OSError):  # a read-only or full store: this process goes on with the program in memory
        pass


def _exported(folder: Path, fn: Callable, statics: tuple, avals):
    """The exported program of ``fn(*statics, *avals)``: read from ``folder``, or exported and written there."""
    from jax import export

    path = folder / (_entry_name(fn, statics, avals) + SUFFIX)
    exp = _read(path)
    if exp is not None and exp.in_tree == jax.tree_util.tree_structure((tuple(avals), {})):
        return exp
    _register(avals)
    exp = export.export(jax.jit(functools.partial(fn, *statics)))(*avals)
    _register(jax.tree_util.tree_unflatten(exp.out_tree, [None] * exp.out_tree.num_leaves))
    _write(path, exp)
    return exp


def _aval(x) -> jax.ShapeDtypeStruct:
    a = jax.typeof(x)
    return jax.ShapeDtypeStruct(a.shape, a.dtype, weak_type=getattr(a, "weak_type", False))


def stored(fn: Callable, *, static_argnums: Sequence[int] = ()) -> Callable:
    """``jax.jit(fn, static_argnums=static_argnums)`` that, while the store is on, traces ``fn``
    through it: the exported program is read from the store (or exported and written there) and called.

    ``static_argnums`` must be the leading positions ``0 .. k-1`` (hashable, with a ``repr`` that
    names their value); the other arguments are pytrees of arrays, passed by position.
    """
    n = len(tuple(static_argnums))
    static = tuple(range(n))
    if tuple(static_argnums) != static:
        raise ValueError(f"static_argnums must be the leading positions, got {tuple(static_argnums)}")
    plain = jax.jit(fn, static_argnums=static)
    through: dict[Path, Callable] = {}  # one jit per store folder: its traces read that folder

    def via(folder: Path) -> Callable:
        def traced(*args):
            statics, dyn = args[:n], args[n:]
            try:
                avals = jax.tree_util.tree_map(_aval, dyn)
                exp = _exported(folder, fn, statics, avals)
            except Exception:  # noqa: BLE001 - the store never fails a run: trace fn itself (its own error, if any)
                return fn(*statics, *dyn)
            return exp.call(*dyn)

        return jax.jit(functools.update_wrapper(traced, fn), static_argnums=static)

    def active() -> Callable:
        folder = _dir
        if folder is None:
            return plain
        j = through.get(folder)
        if j is None:
            j = through[folder] = via(folder)
        return j

    @functools.wraps(fn)
    def call(*args):
        return active()(*args)

    call.trace = lambda *args: active().trace(*args)  # as a jitted function's (the store's state now)
    call.lower = lambda *args: active().lower(*args)
    return call
