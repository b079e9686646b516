"""The ``jaxsal`` command line: ``demo``, ``track``, ``eval``, ``sweep``, ``cache``, ``saliency``.

One module per command (each adds its parser and names its functions in
``COMMANDS``); :mod:`jaxsal.cli.common` holds what they share. Every bad
input (missing or unreadable files, malformed ground truth, a bad ``--init``,
out-of-range options) ends with one line ``jaxsal: error: ...`` naming the
file or flag, and exit status 2, never a traceback. Result files are written
atomically, so an interrupted run never leaves half a file.
"""

from __future__ import annotations

import sys

from jaxsal.cli import cache, evaluate, saliency, sweep, track, trax, tune
from jaxsal.cli.common import EXIT_USAGE, CLIError, Parser, enable_compile_cache

__all__ = ["main", "build_parser"]

_MODULES = (track, evaluate, sweep, tune, cache, saliency, trax)
_NO_JAX_CACHE = ("saliency", "cache")


def build_parser() -> Parser:
    """The ``jaxsal`` argument parser with every command's subparser."""
    p = Parser(prog="jaxsal", description="Visual-saliency + ASVM particle-filter tracking (Chen et al. 2013) in JAX.")
    p.add_argument("--version", action="version", version=f"jaxsal {_version()}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser)
    for module in _MODULES:
        module.add_parsers(sub)
    return p


def _version() -> str:
    from jaxsal import __version__

    return __version__


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``jaxsal`` console script; returns the exit status.

    Called as the console script (``argv`` None), it first raises XLA:CPU's
    small-loop bound (:func:`jaxsal.xla_flags.apply`: faster; ``full``'s boxes move by round-off)
    unless ``XLA_FLAGS`` sets backend options already and lowers the random
    numbers' hash without its rolled loop (:func:`jaxsal.xla_flags.unroll_threefry`:
    the same bits, fewer kernel launches); ``sweep`` then asks for
    up to one CPU device per core, as many as it has compiled calls to fill
    (:func:`jaxsal.xla_flags.host_devices`; its boxes are the same on any
    device count)."""
    if argv is None:
        from jaxsal import xla_flags

        xla_flags.apply()
        xla_flags.unroll_threefry()
    args = build_parser().parse_args(argv)
    args.console = argv is None  # jaxsal sweep then picks its CPU device count (before JAX starts)
    from jaxsal.io import DataError

    commands = {name: fn for module in _MODULES for name, fn in module.COMMANDS.items()}
    try:
        if args.command not in _NO_JAX_CACHE:
            enable_compile_cache(every=args.command == "sweep")
        return commands[args.command](args)
    except (DataError, CLIError) as exc:
        print(f"jaxsal: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("jaxsal: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # python -m jaxsal.cli
    sys.exit(main())
