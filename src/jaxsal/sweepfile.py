"""Sweep files: which tracker configurations ``jaxsal sweep DATASET --grid FILE`` runs.

A sweep file is TOML (read with the standard library's :mod:`tomllib`) with two
optional tables::

    [sweep]
    mode = "full"          # tracker mode: one of jaxsal.presets.PRESETS (default "full")
    particles = 256        # N, an integer >= 1 (default 256)
    tracker_seed = 0       # PRNG seed of the tracker, the same key for every configuration (default 0)
    batch = 64             # configurations per compiled call, an integer >= 1 (default 64)
    sequences = ["Girl", "Couple"]   # optional: only these targets (default: all)
    metric = "auc"         # "auc" or "precision_20": what "best" means (default "auc")

    [params]               # any TrackerParams field, in any order
    lam = [10.0, 17.5, 25.0]                      # a list: one axis of the grid
    svm_weight = { min = 0.0, max = 4.0, num = 5 }  # a range
    sigma_pos = 0.2                               # a number: fixed

A ``[params]`` value is one of

* a **number**: the field is fixed at it in every configuration;
* a non-empty **list of numbers**: one axis of the grid; ``--random`` draws
  from it uniformly;
* a **range** table ``{ min = A, max = B, num = N, log = false }``: for the
  grid, ``N`` points from ``A`` to ``B`` inclusive (``numpy.linspace``, or
  geometric like ``numpy.geomspace`` with ``log = true``; ``N = 1`` gives
  ``A``); ``--random`` draws uniformly from ``[A, B]`` (log-uniformly with
  ``log = true``) and needs no ``num``.

Integers are numbers (``lam = 17`` is 17.0); booleans and strings are not.
Fields the file does not name keep the :class:`~jaxsal.params.TrackerParams`
default, and a configuration (:func:`configurations`) holds only the fields
the file names. The grid is the Cartesian product of the lists and ranges,
fields in file order, the last field varying fastest; a file that sweeps
nothing gives one configuration.

Every mistake in the file (TOML syntax, an unknown table or key, a wrong type,
an empty or nested list, a bad range) raises :class:`SweepFileError` with one
line naming the file and the key, e.g. ``sweep.toml: [params] svm_weight: min (4)
is above max (1)``; an unknown name gets the nearest valid one ("did you mean
'lam_ring'?"). A *value* outside a field's range, NaN or infinite
(TOML has ``nan`` and ``inf``) is not a file error: it makes a bad
configuration, which :func:`split_valid` reports (by
:func:`jaxsal.params.param_problems`) so the runner can skip it by name.

Example:
    >>> spec = parse_sweep('''
    ... [params]
    ... lam = [10, 20]
    ... svm_weight = { min = 0.0, max = 4.0, num = 3 }
    ... ''', "sweep.toml")
    >>> [describe(c) for c in configurations(spec)]
    ['lam=10 svm_weight=0', 'lam=10 svm_weight=2', 'lam=10 svm_weight=4', 'lam=20 svm_weight=0', 'lam=20 svm_weight=2', 'lam=20 svm_weight=4']
    >>> parse_sweep("[params]\\nlamda = 1", "sweep.toml")
    Traceback (most recent call last):
    ...
    jaxsal.sweepfile.SweepFileError: sweep.toml: [params] lamda: unknown parameter (did you mean 'lam'?)
"""

from __future__ import annotations

import dataclasses
import difflib
import itertools
import os
import re
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from jaxsal.io import DataError
from jaxsal.params import TrackerParams, param_problems
from jaxsal.presets import PRESETS

__all__ = [
    "MAX_CONFIGURATIONS",
    "METRICS",
    "Range",
    "SweepFileError",
    "SweepSpec",
    "configurations",
    "describe",
    "load_sweep",
    "parse_sweep",
    "split_valid",
]

METRICS = ("auc", "precision_20")
# A grid (or --random K) larger than this is refused rather than built.
MAX_CONFIGURATIONS = 100_000
_MAX_SEED = 2**32 - 1
_SWEEP_KEYS = ("mode", "particles", "tracker_seed", "batch", "sequences", "metric")
_RANGE_KEYS = ("min", "max", "num", "log")
_TABLES = ("sweep", "params")
_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


class SweepFileError(DataError):
    """A bad sweep file; the one-line message names the file and the key."""


@dataclasses.dataclass(frozen=True)
class Range:
    """A ``[params]`` range ``{ min, max, num, log }``: ``num`` grid points
    (``None``: only for ``--random``), linear or (``log``) geometric."""

    min: float
    max: float
    num: int | None = None
    log: bool = False

    def grid(self) -> tuple[float, ...]:
        """The ``num`` grid points from ``min`` to ``max`` inclusive (endpoints exact)."""
        if self.num is None:
            raise ValueError("a range without num has no grid")
        if self.num == 1:
            return (self.min,)
        v = self._at(np.arange(self.num) / (self.num - 1))
        v[0], v[-1] = self.min, self.max
        return tuple(float(x) for x in v)

    def sample(self, rng: np.random.Generator, size: int) -> list[float]:
        """``size`` draws, uniform (``log``: log-uniform) in ``[min, max]``."""
        v = self._at(rng.random(size))
        with np.errstate(all="ignore"):
            v = np.clip(v, self.min, self.max)  # rounding; NaN stays NaN
        return [float(x) for x in v]

    def _at(self, t: np.ndarray) -> np.ndarray:
        """The range at fractions ``t`` in ``[0, 1]``: linear, or geometric with ``log``."""
        with np.errstate(all="ignore"):
            if self.log:
                lo, hi = np.log(self.min), np.log(self.max)
                return np.exp(lo + (hi - lo) * t)
            return self.min + (self.max - self.min) * t


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep file (see the module docstring for the format).

    Attributes:
      path: The file (or the ``source`` given to :func:`parse_sweep`).
      mode: Tracker mode, a key of :data:`jaxsal.presets.PRESETS`.
      particles: ``N``.
      tracker_seed: PRNG seed of the tracker (the same for every configuration).
      batch: Configurations per compiled call.
      sequences: Only these targets, or ``None`` for all.
      metric: ``"auc"`` or ``"precision_20"``.
      fixed: ``name -> value`` of the fields fixed by a number.
      axes: ``name -> values`` of the fields given a list.
      ranges: ``name -> Range`` of the fields given a range.
      order: Every ``[params]`` name, in file order (the grid's field order).
    """

    path: str
    mode: str = "full"
    particles: int = 256
    tracker_seed: int = 0
    batch: int = 64
    sequences: tuple[str, ...] | None = None
    metric: str = "auc"
    fixed: dict[str, float] = dataclasses.field(default_factory=dict)
    axes: dict[str, tuple[float, ...]] = dataclasses.field(default_factory=dict)
    ranges: dict[str, Range] = dataclasses.field(default_factory=dict)
    order: tuple[str, ...] = ()

    @property
    def swept(self) -> tuple[str, ...]:
        """The fields that vary (lists and ranges), in file order."""
        return tuple(n for n in self.order if n in self.axes or n in self.ranges)

    def grid_size(self) -> int | None:
        """Number of grid configurations, ``None`` if a range has no ``num``."""
        n = 1
        for name in self.swept:
            k = len(self.axes[name]) if name in self.axes else self.ranges[name].num
            if k is None:
                return None
            n *= k
        return n


# --------------------------------------------------------------------------- parsing


def _kind(v: Any) -> str:
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, (int, float)):
        return "a number"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, list):
        return "a list"
    if isinstance(v, dict):
        return "a table"
    return "a date/time"


def _key(name: str) -> str:
    """A key as TOML would write it bare, else quoted (keeps messages on one line)."""
    return name if _BARE_KEY.match(name) else repr(name)


def _suggest(name: str, valid: Sequence[str]) -> str:
    lower = {v.lower(): v for v in valid}
    close = difflib.get_close_matches(name.lower(), list(lower), n=1, cutoff=0.6)
    return f" (did you mean {lower[close[0]]!r}?)" if close else ""


class _Parser:
    def __init__(self, source: str):
        self.source = source

    def fail(self, where: str, what: str) -> SweepFileError:
        return SweepFileError(f"{self.source}: {where}: {what}" if where else f"{self.source}: {what}")

    def number(self, where: str, v: Any, what: str = "must be a number") -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(where, f"{what}, got {_kind(v)}")
        try:
            return float(v)
        except OverflowError:
            raise self.fail(where, f"{v} is too large for a float") from None

    def integer(self, where: str, v: Any, low: int, high: int | None = None) -> int:
        if isinstance(v, bool) or not isinstance(v, int):
            got = repr(v) if isinstance(v, float) else _kind(v)
            raise self.fail(where, f"must be an integer >= {low}, got {got}")
        if v < low or (high is not None and v > high):
            bound = f"an integer >= {low}" if high is None else f"an integer in [{low}, {high}]"
            raise self.fail(where, f"must be {bound}, got {v}")
        return v

    def sweep_table(self, t: Any) -> dict[str, Any]:
        if not isinstance(t, dict):
            raise self.fail("sweep", f"must be a table ([sweep]), got {_kind(t)}")
        out: dict[str, Any] = {}
        for key, v in t.items():
            where = f"[sweep] {_key(key)}"
            if key == "mode":
                if not isinstance(v, str) or v not in PRESETS:
                    got = repr(v) if isinstance(v, str) else _kind(v)
                    raise self.fail(where, f"must be one of {', '.join(PRESETS)}, got {got}"
                                    + (_suggest(v, tuple(PRESETS)) if isinstance(v, str) else ""))
                out[key] = v
            elif key in ("particles", "batch"):
                out[key] = self.integer(where, v, 1)
            elif key == "tracker_seed":
                out[key] = self.integer(where, v, 0, _MAX_SEED)
            elif key == "metric":
                if not isinstance(v, str) or v not in METRICS:
                    got = repr(v) if isinstance(v, str) else _kind(v)
                    raise self.fail(where, f"must be one of {', '.join(METRICS)}, got {got}"
                                    + (_suggest(v, METRICS) if isinstance(v, str) else ""))
                out[key] = v
            elif key == "sequences":
                if not isinstance(v, list):
                    raise self.fail(where, f"must be a list of target names, got {_kind(v)}")
                if not v:
                    raise self.fail(where, "is an empty list (leave it out for every target)")
                seen: set[str] = set()
                for i, s in enumerate(v, 1):
                    if not isinstance(s, str) or not s:
                        got = "an empty string" if s == "" else _kind(s)
                        raise self.fail(where, f"element {i} must be a target name, got {got}")
                    if s in seen:
                        raise self.fail(where, f"lists {s!r} twice")
                    seen.add(s)
                out[key] = tuple(v)
            else:
                hint = self._elsewhere(key, "sweep") or _suggest(key, _SWEEP_KEYS)
                raise self.fail(where, "unknown key" + (hint or f" (keys: {', '.join(_SWEEP_KEYS)})"))
        return out

    def _elsewhere(self, key: str, table: str) -> str:
        if table != "params" and key in TrackerParams._fields:
            return " (a TrackerParams field: put it in [params])"
        if table != "sweep" and key in _SWEEP_KEYS:
            return " (put it in [sweep])"
        return ""

    def params_table(self, t: Any, spec: dict[str, Any]) -> None:
        if not isinstance(t, dict):
            raise self.fail("params", f"must be a table ([params]), got {_kind(t)}")
        fixed, axes, ranges, order = {}, {}, {}, []
        for name, v in t.items():
            where = f"[params] {_key(name)}"
            if name not in TrackerParams._fields:
                hint = self._elsewhere(name, "params") or _suggest(name, TrackerParams._fields)
                raise self.fail(where, f"unknown parameter{hint}" + ("" if hint else " (not a TrackerParams field)"))
            order.append(name)
            if isinstance(v, list):
                if not v:
                    raise self.fail(where, "is an empty list (give at least one value)")
                values = []
                for i, x in enumerate(v, 1):
                    if isinstance(x, list):
                        raise self.fail(where, f"element {i} is a list: nested lists are not allowed")
                    values.append(self.number(where, x, f"element {i} must be a number"))
                axes[name] = tuple(values)
            elif isinstance(v, dict):
                ranges[name] = self.range(where, v)
            else:
                fixed[name] = self.number(
                    where, v, "must be a number, a list of numbers or a range { min = A, max = B, num = N }")
        spec.update(fixed=fixed, axes=axes, ranges=ranges, order=tuple(order))

    def range(self, where: str, t: dict[str, Any]) -> Range:
        for key in t:
            if key not in _RANGE_KEYS:
                raise self.fail(where, f"unknown range key {key!r}{_suggest(key, _RANGE_KEYS)}"
                                " (a range has min, max, num, log)")
        for key in ("min", "max"):
            if key not in t:
                raise self.fail(where, f"a range needs {key} (it has {', '.join(t) or 'no keys'})")
        lo = self.number(where, t["min"], "min must be a number")
        hi = self.number(where, t["max"], "max must be a number")
        num = None
        if "num" in t:
            num = self.integer(f"{where}: num", t["num"], 1)
        log = t.get("log", False)
        if not isinstance(log, bool):
            raise self.fail(where, f"log must be true or false, got {_kind(log)}")
        if lo > hi:
            raise self.fail(where, f"min ({lo:g}) is above max ({hi:g})")
        if log and lo <= 0:
            raise self.fail(where, f"log = true needs min > 0, got min = {lo:g}")
        return Range(lo, hi, num, log)


def parse_sweep(text: str, source: str = "<sweep>") -> SweepSpec:
    """Parse sweep-file text (the format is in the module docstring).

    Args:
      text: TOML text.
      source: Name used in error messages and stored as :attr:`SweepSpec.path`.

    Raises:
      SweepFileError: The text is not TOML or not a valid sweep file.
    """
    if not isinstance(text, str):
        raise TypeError(f"text must be a str, got {type(text).__name__}")
    p = _Parser(source)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise p.fail("", f"invalid TOML: {e}") from None
    except RecursionError:
        raise p.fail("", "invalid TOML: nested too deeply") from None
    spec: dict[str, Any] = {}
    for key, v in doc.items():
        if key == "sweep":
            spec.update(p.sweep_table(v))
        elif key == "params":
            p.params_table(v, spec)
        else:
            hint = p._elsewhere(key, "") or _suggest(key, _TABLES)
            for table, names in (("sweep", _SWEEP_KEYS), ("params", TrackerParams._fields)):
                if not hint and _suggest(key, names):
                    hint = _suggest(key, names)[:-2] + f" in [{table}]?)"
            raise p.fail(_key(key), f"unknown top-level key{hint} (a sweep file has [sweep] and [params])")
    return SweepSpec(path=source, **spec)


def load_sweep(path: str | os.PathLike) -> SweepSpec:
    """Read and parse a sweep file (UTF-8 TOML, a leading BOM is allowed).

    Raises:
      SweepFileError: The file cannot be read, is not UTF-8, is not TOML or
        is not a valid sweep file; the message names the file.
    """
    source = os.fsdecode(path)
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise SweepFileError(f"{source}: cannot read the sweep file: {e.strerror or e}") from None
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise SweepFileError(f"{source}: not UTF-8 text (byte {e.start})") from None
    return parse_sweep(text, source)


# --------------------------------------------------------------------------- configurations


def configurations(spec: SweepSpec, random: int | None = None, seed: int = 0) -> list[dict[str, float]]:
    """The configurations of a sweep: each a dict of the file's fields, in file order.

    Args:
      spec: A parsed sweep file.
      random: ``None`` for the grid (the Cartesian product of the lists and
        ranges, the last field varying fastest); ``K`` for ``K`` random
        configurations, each swept field drawn independently (lists:
        uniform choice, ranges: uniform or log-uniform in ``[min, max]``).
      seed: Seed of ``numpy.random.default_rng`` for ``random`` (same seed,
        same configurations).

    A file that sweeps nothing gives one configuration (its fixed fields), with
    or without ``random``. Values are Python floats; a value may be invalid
    (NaN, out of range): see :func:`split_valid`.

    Raises:
      SweepFileError: A grid with a range without ``num``, or a grid larger
        than :data:`MAX_CONFIGURATIONS`.
      ValueError: ``random`` or ``seed`` is not a valid count / seed.
    """
    swept = spec.swept
    if not swept:
        return [{n: spec.fixed[n] for n in spec.order}]
    if random is None:
        columns = []
        for name in swept:
            if name in spec.axes:
                columns.append(spec.axes[name])
                continue
            r = spec.ranges[name]
            if r.num is None:
                raise SweepFileError(f"{spec.path}: [params] {name}: needs num = N for a grid, or use --random K")
            columns.append(r)
        size = spec.grid_size()
        if size > MAX_CONFIGURATIONS:
            raise SweepFileError(f"{spec.path}: [params]: the grid has {size} configurations, more than "
                                 f"{MAX_CONFIGURATIONS}; use fewer points or --random K")
        columns = [c.grid() if isinstance(c, Range) else c for c in columns]
        rows = [dict(zip(swept, combo)) for combo in itertools.product(*columns)]
    else:
        if isinstance(random, bool) or not isinstance(random, (int, np.integer)) or not 1 <= random <= MAX_CONFIGURATIONS:
            raise ValueError(f"random must be an integer in [1, {MAX_CONFIGURATIONS}], got {random!r}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        rng = np.random.default_rng(int(seed))
        k = int(random)
        draws: dict[str, list[float]] = {}
        for name in swept:
            if name in spec.axes:
                values = spec.axes[name]
                draws[name] = [values[i] for i in rng.integers(0, len(values), size=k)]
            else:
                draws[name] = spec.ranges[name].sample(rng, k)
        rows = [{name: draws[name][i] for name in swept} for i in range(k)]
    return [{n: (row[n] if n in row else spec.fixed[n]) for n in spec.order} for row in rows]


def _fmt(v: Any) -> str:
    try:
        return format(float(v), ".6g")
    except (TypeError, ValueError):
        return repr(v)


def describe(config: Mapping[str, Any]) -> str:
    """A short label of a configuration: ``"lam=17.5 svm_weight=2"`` (``"defaults"`` when empty).

    >>> describe({"lam": 17.5, "svm_weight": 2.0, "sigma_pos": float("nan")})
    'lam=17.5 svm_weight=2 sigma_pos=nan'
    """
    return " ".join(f"{k}={_fmt(v)}" for k, v in config.items()) or "defaults"


def split_valid(
    configs: Sequence[Mapping[str, float]],
) -> tuple[list[tuple[int, dict[str, float]]], list[tuple[int, dict[str, float], str]]]:
    """Split configurations into valid and bad ones (by :func:`jaxsal.params.param_problems`).

    Each configuration is checked as ``TrackerParams(**defaults, **config)``.

    Returns:
      ``(valid, bad)``: ``valid`` holds ``(index, config)``, ``bad`` holds
      ``(index, config, reason)`` with a reason like
      ``"config 3 (lam=nan): lam is NaN"`` (indices into ``configs``).

    >>> valid, bad = split_valid([{"lam": 1.0}, {"lam": float("nan")}])
    >>> [i for i, _ in valid], bad[0][2]
    ([0], 'config 1 (lam=nan): lam is NaN')
    """
    valid, bad = [], []
    for i, c in enumerate(configs):
        config = dict(c)
        problems = param_problems(config)
        if problems:
            bad.append((i, config, f"config {i} ({describe(config)}): {'; '.join(problems)}"))
        else:
            valid.append((i, config))
    return valid, bad
