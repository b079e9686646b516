"""``jaxsal cache``: show or clear the decoded-frame cache (and, on request, the compiled programs)."""

from __future__ import annotations

from pathlib import Path

from jaxsal.cli.common import CLIError

__all__ = ["add_parsers", "COMMANDS"]


def add_parsers(sub) -> None:
    c = sub.add_parser("cache", help="show or clear the decoded-frame cache (opt-in, bounded by $JAXSAL_CACHE_MAX)")
    c.add_argument("--clear", action="store_true", help="remove cached frames (never the compiled programs in xla/)")
    c.add_argument("--older-than", type=float, metavar="DAYS", help="with --clear: only entries unused for DAYS days")
    c.add_argument("--xla", action="store_true", help="with --clear: also remove JAX's compilation cache (xla/)")


def _size(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if n < 1024 or unit == "TiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} TiB"


def _tree_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file()) if folder.is_dir() else 0


def cmd_cache(args) -> int:
    import datetime
    import shutil
    import time

    from jaxsal import frames as frames_mod
    from jaxsal.datasets import cache_root

    root = cache_root()
    if args.older_than is not None and not args.clear:
        raise CLIError("--older-than needs --clear")
    if args.xla and not args.clear:
        raise CLIError("--xla needs --clear")
    if args.older_than is not None and not args.older_than >= 0:
        raise CLIError(f"--older-than must be a number of days >= 0, got {args.older_than}")
    if args.clear:
        older = None if args.older_than is None else datetime.timedelta(days=args.older_than)
        freed = frames_mod.cache_clear(older_than=older)
        if args.xla and (root / "xla").is_dir():
            freed += _tree_bytes(root / "xla")
            shutil.rmtree(root / "xla", ignore_errors=True)
        print(f"freed {_size(freed)} in {root}")
        return 0
    entries = frames_mod.cache_info()
    total = sum(e.bytes for e in entries)
    limit = frames_mod.cache_limit()
    print(f"frame cache {root / 'frames'}: {len(entries)} entries, {_size(total)} of "
          f"{_size(limit) if limit else 'no cache ($JAXSAL_CACHE_MAX=0)'}")
    for e in entries:
        shape = "x".join(map(str, e.shape[1::-1])) if e.shape else "?"
        age = (time.time() - e.last_used) / 86400
        print(f"  {e.name:<32} {e.frames:>6} frames {shape:>10} {_size(e.bytes):>10}  used {age:.1f} days ago")
    xla_limit = frames_mod.compile_cache_limit()
    print(f"compiled programs {root / 'xla'}: {_size(_tree_bytes(root / 'xla'))} of "
          f"{_size(xla_limit) if xla_limit else 'no cache ($JAXSAL_JAX_CACHE_MAX=0)'}")
    return 0


COMMANDS = {"cache": cmd_cache}
