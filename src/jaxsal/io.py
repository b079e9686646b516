"""File I/O shared by the package: the input error type, atomic writes, text tables.

* :class:`DataError`: every bad input file or folder (a ``ValueError``) with a
  one-line message ``<file>[:<line>[:<column>]]: <what is wrong>``; the command
  line prints it and exits with status 2.
* Atomic writes: a result file is written to a temporary file in the same
  folder and renamed into place (``os.replace``), so a reader never sees half
  a file and a killed run leaves none. The file gets ordinary permissions
  (``0o666`` less the umask, not ``mkstemp``'s ``0o600``). A folder that cannot
  be created or written is a :class:`DataError` naming the path.
* :func:`read_lines` / :func:`parse_table`: text files of numbers separated by
  commas, tabs or spaces (LF, CRLF or CR line ends, a UTF-8 BOM), as the
  tracking benchmarks ship them.
"""

from __future__ import annotations

import contextlib
import os
import re
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

__all__ = ["DataError", "file_mode", "atomic_output", "atomic_write_text", "read_lines", "parse_table", "NUMBER_RE"]

NUMBER_RE = re.compile(r"^[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?$|^[+-]?nan$", re.I)
_SPLIT_RE = re.compile(r"\s*,\s*|\s*\t\s*|\s+")


class DataError(ValueError):
    """A bad input file or folder; the message names the file (and line)."""


def file_mode() -> int:
    """The mode ``open()`` would give a new file: ``0o666`` less the process umask."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def _cannot_write(path: Path, exc: OSError) -> DataError:
    return DataError(f"{path}: cannot write ({exc.strerror or exc})")


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, *, suffix: str = "") -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; renamed to ``path`` when the block succeeds.

    For writers that need a file name (a video writer, a memory map). The
    folder is created; on any exception the temporary file is removed and
    ``path`` is left as it was.

    Raises:
      DataError: the folder cannot be created or written.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        # ".tmp" inside the name, ``suffix`` last: writers that choose a format by extension (OpenCV) still can
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.tmp-", suffix=suffix, dir=path.parent)
        os.close(fd)
    except OSError as exc:
        raise _cannot_write(path, exc) from None
    try:
        yield Path(tmp)
        os.chmod(tmp, file_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8, ``\\n`` line ends) to ``path`` atomically; returns the path."""
    path = Path(path)
    with atomic_output(path) as tmp:
        try:
            with open(tmp, "w", encoding="utf-8", newline="\n") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
        except OSError as exc:
            raise _cannot_write(path, exc) from None
    return path


def read_lines(path: str | os.PathLike) -> list[str]:
    """The lines of a UTF-8 (or ASCII) text file, trailing blank lines dropped.

    Raises:
      DataError: missing, unreadable, or not UTF-8 (naming the line).
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise DataError(f"{path}: file not found") from None
    except OSError as e:
        raise DataError(f"{path}: cannot read ({e.strerror})") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line = raw[: e.start].count(b"\n") + 1
        raise DataError(f"{path}:{line}: not UTF-8/ASCII text") from None
    lines = text.splitlines()  # LF, CRLF and CR alike
    while lines and not lines[-1].strip():
        lines.pop()
    return lines


def parse_table(path: str | os.PathLike, widths: tuple[int, ...]) -> np.ndarray:
    """Numbers separated by commas, tabs or spaces; every row one of ``widths`` wide, all alike.

    Returns:
      ``(rows, width)`` float64 (``nan`` allowed, ``inf`` rejected).

    Raises:
      DataError: ``file:line[:column]`` of an empty file or line, a wrong count, or text.
    """
    path = Path(path)
    lines = read_lines(path)
    if not lines:
        raise DataError(f"{path}: empty file, expected rows of {' or '.join(map(str, widths))} numbers")
    rows, width = [], None
    for i, line in enumerate(lines, start=1):
        s = line.strip()
        if not s:
            raise DataError(f"{path}:{i}: empty line inside the file")
        fields = _SPLIT_RE.split(s)
        if width is None:
            if len(fields) not in widths:
                hint = " (x,y,w,h or a polygon)" if 4 in widths else ""
                raise DataError(f"{path}:{i}: {len(fields)} values, expected "
                                f"{' or '.join(map(str, widths))}{hint}")
            width = len(fields)
        elif len(fields) != width:
            raise DataError(f"{path}:{i}: {len(fields)} values, expected {width} like line 1")
        for j, f in enumerate(fields, start=1):
            if not NUMBER_RE.match(f):
                what = "empty field" if f == "" else f"not a number: {f!r}"
                raise DataError(f"{path}:{i}:{j}: {what}")
        rows.append([float(f) for f in fields])
    return np.asarray(rows, dtype=np.float64)
