"""What the commands share: the one-line error type, argument types, presets, output checks.

Every bad input ends with one line ``jaxsal: error: ...`` naming the file,
line or flag, and exit status 2 (:class:`CLIError`, or a
:class:`jaxsal.io.DataError` from the loaders); never a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import os
from pathlib import Path

__all__ = ["CLIError", "Parser", "EXIT_USAGE", "int_at_least", "positive_int", "nonneg_int", "init_box", "host_port",
           "add_tracker_options", "config_params", "enable_compile_cache", "writable", "write_boxes", "target_paths",
           "select", "start_distributed", "add_param_options", "param_assignment", "ParamChoice", "chosen_params",
           "load_param_file", "params_record"]

EXIT_USAGE = 2


class CLIError(Exception):
    """A user-facing error: printed as one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``jaxsal: error: ...``, exit 2), no usage dump."""

    def error(self, message):
        self.exit(EXIT_USAGE, f"jaxsal: error: {message} (see {self.prog} --help)\n")


def int_at_least(flag, low):
    """argparse type: an integer >= ``low``, with a one-line message naming ``flag``."""

    def parse(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag} must be an integer, got {text!r}") from None
        if v < low:
            raise argparse.ArgumentTypeError(f"{flag} must be >= {low}, got {v}")
        return v

    return parse


def positive_int(flag):
    return int_at_least(flag, 1)


def nonneg_int(flag):
    return int_at_least(flag, 0)


def init_box(text):
    from jaxsal.datasets import parse_box

    try:
        return parse_box(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--init: {exc}") from None


def add_tracker_options(sp, default_mode="full"):
    """``--particles``, ``--seed`` and ``--mode`` (a preset name) of the tracking commands."""
    from jaxsal.presets import PRESETS

    sp.add_argument("--particles", type=positive_int("--particles"), default=256, help="particle count N (default 256)")
    sp.add_argument("--seed", type=nonneg_int("--seed"), default=0, help="random seed (default 0)")
    sp.add_argument("--mode", choices=tuple(PRESETS), default=default_mode,
                    help=f"tracker preset: color, saliency, fused (eq. 10), asvm (+ASVM), full (the default tracker), "
                         f"paper (as printed); default {default_mode}")


def config_params(args, mode=None, *, record_particles=False, chosen=None):
    """The preset ``(config, params)`` of ``--mode`` (or ``mode``) with ``--particles``,
    and the parameter values of ``chosen`` (a :class:`ParamChoice`) on top; a one-line
    error when the result is invalid (e.g. ``w_color, w_intensity, w_motion`` all 0)."""
    from jaxsal.params import param_problems
    from jaxsal.presets import preset

    name = mode or args.mode
    values = dict(chosen.values) if chosen is not None else {}
    try:
        config, params = preset(name, n_particles=args.particles, record_particles=record_particles)
    except ValueError as exc:
        raise CLIError(f"--particles {args.particles} with --mode {name}: {exc}") from None
    params = params._replace(**values)
    problems = param_problems(params)
    if problems:
        raise CLIError(f"{chosen.describe_sources() if values else '--mode ' + name}: {problems[0]} (with --mode {name})")
    return config, params


# ----------------------------------------------------------------- --param / --params / --rank
def add_param_options(sp) -> None:
    """``--param NAME=VALUE`` (repeatable), ``--params FILE`` and ``--rank K`` of ``track`` and ``eval``."""
    sp.add_argument("--param", type=param_assignment, action="append", default=[], metavar="NAME=VALUE",
                    help="set a TrackerParams field (repeatable; wins over --params), e.g. --param lam=20")
    sp.add_argument("--params", metavar="FILE",
                    help="parameters from a TOML file's [params] table (one number each), or a 'jaxsal sweep' "
                         "results.json (or a tune results.json): its best configuration, or --rank K")
    sp.add_argument("--rank", type=positive_int("--rank"), metavar="K",
                    help="with --params RESULTS.json: use the K-th best configuration (default 1, the best)")


def param_assignment(text: str) -> tuple[str, float]:
    """argparse type of ``--param``: ``NAME=VALUE`` with a known name and a real number."""
    from jaxsal.params import TrackerParams, param_problems

    name, sep, value = text.partition("=")
    name, value = name.strip(), value.strip()
    if not sep or not name or not value:
        raise argparse.ArgumentTypeError(f"--param must be NAME=VALUE, got {text!r}")
    if name not in TrackerParams._fields:
        raise argparse.ArgumentTypeError(f"--param {name}: {_unknown_param(name)}")
    try:
        v = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--param {name}: {value!r} is not a number") from None
    problems = param_problems({name: v})
    if problems:
        raise argparse.ArgumentTypeError(f"--param {name}: {problems[0]}")
    return name, v


def _unknown_param(name: str) -> str:
    import dataclasses
    import difflib

    from jaxsal.config import TrackerConfig
    from jaxsal.params import TrackerParams

    if name in {f.name for f in dataclasses.fields(TrackerConfig)}:
        flag = {"n_particles": "--particles"}.get(name, "--mode")
        return f"a TrackerConfig field (a shape or a switch), not a TrackerParams value: set it with {flag}"
    close = difflib.get_close_matches(name, TrackerParams._fields, n=1, cutoff=0.6)
    return "unknown parameter" + (f" (did you mean {close[0]!r}?)" if close else " (not a TrackerParams field)")


class ParamChoice:
    """The parameter values a command line chose: ``values`` (name -> float), where each
    came from (``sources``: name -> ``"--param"`` or the file), and what the file says
    about itself (``origin``: path, rank, mode, its mean AUC ...)."""

    def __init__(self, values=None, sources=None, origin=None):
        self.values = dict(values or {})
        self.sources = dict(sources or {})
        self.origin = dict(origin or {})

    def describe_sources(self) -> str:
        flags = sorted({"--param" if s == "--param" else f"--params {s}" for s in self.sources.values()})
        return " / ".join(flags) or "parameters"

    def describe(self) -> str:
        """``lam=20 sigma_pos=0.2`` (or ``preset defaults``)."""
        if not self.values:
            return "preset defaults"
        return " ".join(f"{k}={format(v, '.6g')}" for k, v in self.values.items())


def chosen_params(args) -> ParamChoice:
    """Load ``--params`` (with ``--rank``) and apply ``--param`` on top; every value checked.

    Fails with one line naming the flag (and file) and the parameter, before any tracking.
    """
    rank = getattr(args, "rank", None)
    path = getattr(args, "params", None)
    if rank is not None and path is None:
        raise CLIError("--rank needs --params RESULTS.json (a sweep's results)")
    values, sources, origin = {}, {}, {}
    if path is not None:
        values, origin = load_param_file(path, rank)
        sources = {k: str(path) for k in values}
    for name, v in getattr(args, "param", None) or []:
        values[name] = v
        sources[name] = "--param"
    file_mode = origin.get("mode")
    modes = getattr(args, "mode", None)
    modes = [modes] if isinstance(modes, str) else list(modes or [])
    if file_mode and values and any(m != file_mode for m in modes):
        import sys

        print(f"jaxsal: note: {path} was searched with mode {file_mode}; applying its parameters to "
              f"--mode {' '.join(modes)}", file=sys.stderr)
    return ParamChoice(values, sources, origin)


def load_param_file(path, rank: int | None = None) -> tuple[dict[str, float], dict]:
    """The parameter values of ``path`` and what the file says about them.

    * ``*.json``: a ``jaxsal sweep`` ``results.json`` (``"configurations"``, best
      first, each with ``"rank"`` and the swept values) or a tune record
      (``"ranked"``, each with ``"params"``): the configuration of rank ``rank``
      (default 1, the best). Keys that are not ``TrackerParams`` fields
      (scores, ids) are ignored.
    * anything else: a TOML file whose ``[params]`` table gives one number per
      field (a sweep file with no lists or ranges), checked as ``jaxsal sweep``
      checks its files.

    Raises:
      CLIError / DataError: unreadable or malformed file, no such rank, a
        list or range in the TOML, or a value :func:`jaxsal.params.param_problems`
        rejects (naming the file and the parameter).
    """
    import json

    from jaxsal.params import TrackerParams, param_problems

    p = Path(path)
    if not p.is_file():
        raise CLIError(f"--params {p}: file not found")
    origin: dict = {"file": str(p)}
    if p.suffix.lower() == ".json":
        try:
            doc = json.loads(p.read_text(encoding="utf-8-sig"))
        except UnicodeDecodeError:
            raise CLIError(f"--params {p}: not UTF-8 text") from None
        except json.JSONDecodeError as e:
            raise CLIError(f"--params {p}:{e.lineno}:{e.colno}: invalid JSON ({e.msg})") from None
        k = 1 if rank is None else rank
        if isinstance(doc, dict) and isinstance(doc.get("configurations"), list):
            rows = [r for r in doc["configurations"] if isinstance(r, dict)]
            row = next((r for r in rows if r.get("rank") == k), rows[k - 1] if 0 < k <= len(rows) else None)
            if row is None:
                raise CLIError(f"--rank {k}: {p} has {len(rows)} configurations")
            raw = {n: row[n] for n in row if n in TrackerParams._fields}
            origin.update(kind="sweep", rank=k, config=row.get("config"), id=row.get("id"),
                          mean_auc=row.get("mean_auc"), mode=doc.get("mode"))
        elif isinstance(doc, dict) and isinstance(doc.get("ranked"), list):
            rows = doc["ranked"]
            if not 0 < k <= len(rows):
                raise CLIError(f"--rank {k}: {p} has {len(rows)} configurations")
            raw = rows[k - 1].get("params") if isinstance(rows[k - 1], dict) else None
            if not isinstance(raw, dict):
                raise CLIError(f"--params {p}: ranked[{k - 1}] has no \"params\" table")
            unknown = [n for n in raw if n not in TrackerParams._fields]
            if unknown:
                raise CLIError(f"--params {p}: ranked[{k - 1}].params.{unknown[0]}: {_unknown_param(unknown[0])}")
            origin.update(kind="tune", rank=k, mean_auc=rows[k - 1].get("mean_auc"), mode=doc.get("mode"))
        else:
            raise CLIError(f"--params {p}: not a sweep's results.json (no \"configurations\") nor a tune record "
                           "(no \"ranked\")")
        values = {}
        for n, v in raw.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)) or v is None:
                raise CLIError(f"--params {p}: {n} must be a number, got {v!r}")
            values[n] = float(v)
    else:
        if rank is not None:
            raise CLIError(f"--rank {rank}: {p} is a TOML parameter file with one setting (--rank is for results.json)")
        from jaxsal.io import DataError
        from jaxsal.sweepfile import load_sweep

        try:
            spec = load_sweep(p)  # a SweepFileError names the file and the key
        except DataError as exc:
            raise CLIError(f"--params {exc}") from None
        if spec.swept:
            raise CLIError(f"--params {p}: [params] {spec.swept[0]} is a list or range (a sweep axis); give one "
                           "number per parameter, or run 'jaxsal sweep' and pass its results.json")
        values = dict(spec.fixed)
        origin.update(kind="toml")
    for n, v in values.items():
        problems = param_problems({n: v})
        if problems:
            raise CLIError(f"--params {p}: {problems[0]}")
    return values, origin


def params_record(args, mode: str, params, chosen: ParamChoice | None) -> dict:
    """What a result file records about the parameters: the mode, N, seed, every
    ``TrackerParams`` value used, the overrides and where they came from."""
    return {"mode": mode, "particles": args.particles, "seed": args.seed,
            "params": {k: float(v) for k, v in params._asdict().items()},
            "overrides": dict(chosen.values) if chosen else {},
            "sources": dict(chosen.sources) if chosen else {},
            "from_file": dict(chosen.origin) if chosen and chosen.origin else None}


MIN_CACHED_COMPILE_S = 0.25


def enable_compile_cache(every: bool = False):
    """JAX's persistent compilation cache, so a second run of the same shapes compiles nothing
    (programs that compile in :data:`MIN_CACHED_COMPILE_S` or more; ``every``: all, as a sweep wants). It holds
    compiled programs only (a few MiB each, never frames), within :func:`jaxsal.frames.compile_cache_limit`
    (``$JAXSAL_JAX_CACHE_MAX``, default 1 GiB, least recently used evicted; ``0``: no cache). With it,
    the store of exported programs (:mod:`jaxsal.exported`) in its folder's ``exported/``, unless
    ``$JAXSAL_EXPORTED`` is ``0``."""
    import jax

    from jaxsal import exported
    from jaxsal.datasets import cache_root
    from jaxsal.frames import compile_cache_limit

    limit = compile_cache_limit()
    if limit == 0:
        return
    path = os.environ.get("JAXSAL_JAX_CACHE") or str(cache_root() / "xla")
    _give_access_times(Path(path))
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_compilation_cache_max_size", limit)
    # a frame size's features programs compile in ~0.6-1 s: kept too (JAX's default bound is 1 s)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0 if every else MIN_CACHED_COMPILE_S)
    # and the tracker's init and step programs exported in it, so a new process need not trace them
    # ($JAXSAL_EXPORTED=0: not)
    if os.environ.get("JAXSAL_EXPORTED", "1") != "0":
        exported.enable(Path(path) / "exported")


def _give_access_times(path: Path) -> None:
    """Gives every entry of a compilation cache written without a size bound (jaxsal < 0.3, or JAX's
    own default) the access-time file that JAX's bounded cache reads for every entry: without one,
    JAX 0.10 fails to write any new entry (``FileNotFoundError`` for ``<key>-atime``). The file holds
    the entry's modification time (nanoseconds, 8 bytes little-endian), as JAX writes it."""
    if not path.is_dir():
        return
    for entry in path.glob("*-cache"):
        atime = entry.with_name(entry.name.removesuffix("-cache") + "-atime")
        if not atime.exists():
            with contextlib.suppress(OSError):  # removed meanwhile, or a read-only cache: JAX copes
                atime.write_bytes(entry.stat().st_mtime_ns.to_bytes(8, "little"))


def write_boxes(path, boxes):
    from jaxsal.io import atomic_write_text

    atomic_write_text(Path(path), "".join(f"{x:.3f},{y:.3f},{w:.3f},{h:.3f}\n" for x, y, w, h in boxes))


def target_paths(out: str, k: int) -> list[Path]:
    """``out`` for one target; ``stem.1.suffix`` ... for ``k`` targets."""
    p = Path(out)
    if k == 1:
        return [p]
    return [p.with_name(f"{p.stem}.{i + 1}{p.suffix or '.txt'}") for i in range(k)]


def select(seqs, names, where: str, dataset):
    """The sequences named (all when ``names`` is empty); a one-line error for names the dataset lacks."""
    if not names:
        return seqs
    have = {s.name for s in seqs}
    missing = [n for n in names if n not in have]
    if missing:
        raise CLIError(f"{where}: not in {dataset}: {', '.join(missing)}")
    return [s for s in seqs if s.name in set(names)]


def start_distributed(args) -> None:
    """``jax.distributed.initialize`` (gloo collectives on CPU) from the flags or the environment."""
    import jax

    if not args.distributed:
        if args.coordinator or args.num_processes or args.process_id is not None:
            raise CLIError("--coordinator, --num-processes and --process-id need --distributed")
        return
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    try:
        jax.distributed.initialize(args.coordinator, num_processes=args.num_processes, process_id=args.process_id)
    except Exception as exc:  # noqa: BLE001 - whatever the runtime raises, the user gets one line
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CLIError(f"--distributed: cannot start: {msg}") from None


def writable(flag: str, folder: Path) -> None:
    """Create ``folder`` and check a file can be written there (one-line error otherwise)."""
    import tempfile

    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".probe-"):
            pass
    except OSError as exc:
        raise CLIError(f"{flag} {folder}: cannot write there: {exc.strerror or exc}") from None


def host_port(text: str) -> str:
    """argparse type of ``--coordinator``: ``HOST:PORT``."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(f"--coordinator must be HOST:PORT, got {text!r}")
    return text
