"""What every experiment records about the machine: the CPU's name and the widest vector instructions it has;
and the source it ran (:func:`source`).

XLA compiles for the host's instruction set, so two hosts that both call
themselves "AMD EPYC" round differently when one has AVX-512 and the other
not (``jaxsal demo``: AUC 0.627 on one, 0.644 on the other; README, known
limits). The name alone does not tell them apart; the name with its ISA does.
"""

from __future__ import annotations

import platform
import subprocess
from pathlib import Path

__all__ = ["cpu", "source"]

ROOT = Path(__file__).resolve().parent.parent


def source() -> str:
    """The checkout's short HEAD, with ``" (modified tree)"`` when ``src/`` has uncommitted changes."""
    def git(*args):
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True).stdout.strip()

    return git("rev-parse", "--short", "HEAD") + (" (modified tree)" if git("status", "--porcelain", "--", "src") else "")


def cpu() -> str:
    """``"<model name> (<ISA>)"``, e.g. ``"AMD EPYC (AVX-512)"``; ISA one of AVX-512, AVX2, AVX, SSE, or omitted."""
    name, flags = platform.processor() or "unknown CPU", set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name") and name == (platform.processor() or "unknown CPU"):
                name = line.split(":", 1)[1].strip()
            elif line.startswith("flags") and not flags:
                flags = set(line.split(":", 1)[1].split())
    except OSError:
        return name
    for isa, flag in (("AVX-512", "avx512f"), ("AVX2", "avx2"), ("AVX", "avx"), ("SSE4.2", "sse4_2")):
        if flag in flags:
            return f"{name} ({isa})"
    return name
