"""XLA's CPU runtime: a small batch's trial loop compiled into one kernel.

XLA's CPU backend runs a loop body as a sequence of kernels, at a fixed cost per
kernel (about 0.1 us: the thunk executor's dispatch and the buffers between them).
A sample of the paper arm is 18 kernels, so for a batch of a few runs that cost is
most of a sample. XLA also has a pass (``SmallWhileLoopHoistingPass``) that
compiles a whole ``while`` loop into one kernel, with no dispatch per kernel, when
one iteration of the loop accesses fewer than
``xla_cpu_small_while_loop_byte_threshold`` bytes (its default: 1 KiB, less than
one sample of one run). Such a loop runs on one thread: faster for a few runs,
slower for many (docs/performance.md, "Thresholds").
:data:`jilc.engine.thresholds.HOIST_BYTES` raises the bound to the bytes of one
sample of ``HOIST_RUNS`` paper-arm runs, so that batches of up to that many runs per
device take the one-kernel loop and larger ones (and the pipelined calls of 32
trials) keep the vectorised, multi-threaded kernels.

The bound is an XLA option of the process (an ``XLA_FLAGS`` entry) read when the
CPU backend starts; :func:`set_small_loop_bytes` adds it, and
:func:`jilc.use_host_devices`, which the CLI, the bench and the notebook call
before their first JAX operation, calls it. ``import jilc`` sets nothing. An
``XLA_FLAGS`` that already names ``--xla_backend_extra_options`` is left as it is.
"""

from __future__ import annotations

import os
import re

from .thresholds import HOIST_BYTES

__all__ = ["HOIST_OPTION", "with_small_loop_bytes", "set_small_loop_bytes", "small_loop_bytes"]

HOIST_OPTION = "xla_cpu_small_while_loop_byte_threshold"
_EXTRA = "--xla_backend_extra_options"


def with_small_loop_bytes(xla_flags: str, threshold: int = HOIST_BYTES) -> str:
    """``xla_flags`` with the one-kernel loop bound ``threshold`` added, unless they
    already name ``--xla_backend_extra_options`` (the caller's choice wins)."""
    if isinstance(threshold, bool) or not (isinstance(threshold, int) and threshold >= 0):
        raise ValueError(f"loop_bytes: must be an integer >= 0, got {threshold!r}")
    if _EXTRA in xla_flags:
        return xla_flags
    return " ".join(filter(None, (xla_flags.strip(), f"{_EXTRA}={HOIST_OPTION}={threshold}")))


def set_small_loop_bytes(threshold: int = HOIST_BYTES) -> None:
    """Add the bound to this process's ``XLA_FLAGS`` (and so to its subprocesses').

    It takes effect only if the CPU backend has not started yet (before the first JAX
    operation); afterwards it changes nothing but the environment of subprocesses.
    """
    os.environ["XLA_FLAGS"] = with_small_loop_bytes(os.environ.get("XLA_FLAGS", ""), threshold)


def small_loop_bytes(xla_flags: str | None = None) -> int | None:
    """The bound that ``xla_flags`` (default: this process's ``XLA_FLAGS``) set, None
    if they set none (XLA's default, 1 KiB, then applies)."""
    flags = os.environ.get("XLA_FLAGS", "") if xla_flags is None else xla_flags
    m = re.search(rf"{HOIST_OPTION}=(\d+)", flags)
    return int(m.group(1)) if m else None
