"""Where a sweep's configurations run: a 1-D device mesh, placement, gathering, agreement.

The configuration axis is sharded over a :class:`jax.sharding.Mesh` named
``"config"`` of every device of every process (one GPU, several forced CPU
devices, several hosts after :func:`jax.distributed.initialize`). Frames and
features are replicated. Boxes are gathered to every process after each
chunk. :func:`agree` makes every process stop together, with the same
one-line message, when one of them cannot go on (a frame it cannot decode),
instead of the others waiting for the runtime's heartbeat timeout.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding

__all__ = ["AXIS", "config_mesh", "put", "fetch", "agree", "all_equal"]

AXIS = "config"
_MESSAGE_BYTES = 1024


def config_mesh(devices: Sequence[jax.Device] | None = None) -> Mesh:
    """A 1-D :class:`~jax.sharding.Mesh` named ``"config"`` over ``devices``
    (default: every device of every process, i.e. ``jax.devices()``)."""
    devs = list(jax.devices() if devices is None else devices)
    if not devs:
        raise ValueError("config_mesh needs at least one device")
    return Mesh(np.asarray(devs, dtype=object), (AXIS,))


def put(x, sharding: NamedSharding) -> jax.Array:
    """A global array from a host array every process holds in full."""
    x = np.asarray(x)
    if sharding.is_fully_addressable:
        return jax.device_put(x, sharding)
    return jax.make_array_from_callback(x.shape, sharding, lambda idx: x[idx])


def fetch(x: jax.Array) -> np.ndarray:
    """The whole of a (possibly multi-process) array, on every process."""
    if getattr(x, "is_fully_addressable", True):
        return np.asarray(x)
    from jax.experimental import multihost_utils

    return np.asarray(multihost_utils.process_allgather(x, tiled=True))


def agree(error: BaseException | None, kind: type[BaseException] = ValueError) -> None:
    """Every process learns whether any process failed; all raise the first failure's message.

    Call it at the same point on every process (it is a collective when
    ``jax.process_count() > 1``). ``error`` is this process's exception or
    ``None``. With one process a failure is re-raised as it is.

    Raises:
      ``kind``: with ``"process I: <message>"`` of the lowest-numbered failing
        process, on every process (the failing one re-raises its own error).
    """
    if jax.process_count() == 1:
        if error is not None:
            raise error
        return
    from jax.experimental import multihost_utils

    msg = b"" if error is None else str(error).encode()[: _MESSAGE_BYTES - 1]
    buf = np.zeros(_MESSAGE_BYTES + 1, np.uint8)
    buf[0] = 0 if error is None else 1
    buf[1 : 1 + len(msg)] = np.frombuffer(msg, np.uint8)
    every = np.asarray(multihost_utils.process_allgather(buf))  # (processes, bytes)
    failed = np.flatnonzero(every[:, 0])
    if failed.size == 0:
        return
    if error is not None:
        raise error
    first = int(failed[0])
    text = bytes(every[first, 1:]).rstrip(b"\0").decode(errors="replace")
    raise kind(f"process {first}: {text}")


def all_equal(value: bytes, message: str) -> None:
    """Raise ``ValueError(message)`` on every process unless all pass the same ``value``."""
    if jax.process_count() == 1:
        return
    from jax.experimental import multihost_utils

    try:
        multihost_utils.assert_equal(np.frombuffer(value, np.uint8), message)
    except AssertionError:
        raise ValueError(message) from None
