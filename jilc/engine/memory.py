"""How much memory a batch needs, how much there is, and how a batch is split to fit.

A run of B runs keeps two kinds of memory. On the host, for the whole batch: the
results' u and q (B, N+1, n), the per-iteration histories, saved trajectories, and
with checkpoints a copy of u. On the devices, for the runs being computed: u_k and
u_{k+1} on the sample grid (and the recorded positions when every trial records them).
A batch whose device part does not fit runs as a sequence of sub-batches
(:mod:`jilc.engine.subbatch`); only a batch whose host part (or one sub-batch of one
run per device) does not fit is refused.

What is available: on a CPU backend the devices are the host, so host and device
parts share ``MemAvailable`` of /proc/meminfo; on an accelerator each device's free
memory (``Device.memory_stats()``) bounds the device part and the host's bounds the
host part. ``memory_budget=`` of :func:`jilc.run_ilc`, or ``$JILC_MEMORY_BUDGET``
(bytes, or with a K/M/G/T suffix), replaces the measured figure: on a CPU backend the
whole run's, on an accelerator each device's.
"""

from __future__ import annotations

import math
import os
from typing import NamedTuple

from .thresholds import RECORD_GRID_BYTES

__all__ = ["BUDGET_ENV", "records_every_trial", "memory_estimate", "host_bytes",
           "device_bytes", "available_memory", "Available", "available", "parse_bytes", "Plan", "plan_batch",
           "check_memory"]

BUDGET_ENV = "JILC_MEMORY_BUDGET"
_VALUE = 8  # bytes per value: float64 (a float32 run needs less on device; the estimate does not count on it)


def _grid(B: int, N: int, n: int) -> int:
    """Bytes of one (N+1, B, n) array of float64: u, or the positions."""
    return _VALUE * (N + 1) * B * n


def memory_estimate(B: int, N: int, n: int, K: int, M: int = 0) -> int:
    """Bytes one call of B runs on N+1 samples needs at its peak (float64), roughly.

    The feed-forward lives on the sample grid: u_k and u_{k+1} are (N+1, B, n) each
    on device during a trial; at the end the results' u and q are on the host while
    u and the recorded positions are on device (four grids; measured at B = 4096,
    dt = 1e-3: 2.8 GB with 0.6 GB per grid). Histories are (B, K, n); saved
    trajectories (B, K, M, n) and the last trial's positions on the host.
    This is ``host_bytes(B, ...) + device_bytes(B, ...)``.
    """
    return host_bytes(B, N, n, K, M) + device_bytes(B, N, n, M)


def host_bytes(B: int, N: int, n: int, K: int, M: int = 0, checkpoint: bool = False) -> int:
    """Bytes the host holds for the whole batch: the results' u and q (two grids), the
    histories, saved trajectories, and with ``checkpoint`` the state's copy of u."""
    return (2 + bool(checkpoint)) * _grid(B, N, n) + _VALUE * B * K * (2 * n + 4) + (_VALUE * B * K * M * n if M else 0)


def records_every_trial(B: int, N: int, n: int, M: int = 0) -> bool:
    """Every trial of B runs (one trial per call) records its positions on device, one
    more grid: trajectories are saved (``M``), or one grid is at most
    :data:`jilc.engine.thresholds.RECORD_GRID_BYTES`. Otherwise the last trials'
    positions come from one measuring rerun at the end (a second compiled program)."""
    return bool(M) or _grid(B, N, n) <= RECORD_GRID_BYTES


def device_bytes(B: int, N: int, n: int, M: int = 0, record: bool | None = None) -> int:
    """Bytes the devices hold while B runs are computed: u_k and u_{k+1} (two grids),
    and the recorded positions when every trial records them (``record``; default
    :func:`records_every_trial` of these B runs)."""
    record = records_every_trial(B, N, n, M) if record is None else record
    return (2 + bool(record)) * _grid(B, N, n)


def available_memory() -> int | None:
    """MemAvailable of /proc/meminfo in bytes (None where it cannot be read)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def parse_bytes(value, name: str = "memory_budget") -> int:
    """A byte count: an integer, or a number with a K, M, G or T suffix (powers of 1024)."""
    text = str(value).strip().upper().removesuffix("B").removesuffix("I")
    scale = 1
    if text and text[-1] in "KMGT":
        scale, text = 1024 ** ("KMGT".index(text[-1]) + 1), text[:-1]
    try:
        number = float(text)
    except ValueError:
        number = math.nan
    if isinstance(value, bool) or not (math.isfinite(number) and number * scale >= 1):
        raise ValueError(f"{name}: must be a number of bytes >= 1 (e.g. 4000000000 or 4G), got {value!r}")
    return int(number * scale)


class Available(NamedTuple):
    """Bytes available: ``shared`` (CPU: host and devices are one memory), or ``host``
    and ``device`` (each device's) apart; None where unknown."""

    shared: int | None = None
    host: int | None = None
    device: int | None = None
    forced: bool = False


def _device_free() -> int | None:
    """The least free memory of this process's devices (accelerators), or None."""
    import jax

    free = []
    for d in jax.local_devices():
        stats = d.memory_stats() or {}
        if "bytes_limit" in stats:
            free.append(stats["bytes_limit"] - stats.get("bytes_in_use", 0))
    return min(free) if free else None


def available(memory_budget=None) -> Available:
    """What this process may use (see the module's docstring for the sources)."""
    import jax

    forced = memory_budget if memory_budget is not None else os.environ.get(BUDGET_ENV) or None
    if forced is not None:
        forced = parse_bytes(forced, "memory_budget" if memory_budget is not None else BUDGET_ENV)
    if jax.default_backend() == "cpu":
        return Available(shared=forced if forced is not None else available_memory(), forced=forced is not None)
    return Available(host=available_memory(), device=forced if forced is not None else _device_free(),
                     forced=forced is not None)


class Plan(NamedTuple):
    """Runs per sub-batch (a multiple of the device count) and how many sub-batches."""

    size: int
    count: int


def _gib(x: int) -> str:
    return f"{x / 2**30:.1f}"


def plan_batch(B: int, N: int, n: int, K: int, M: int = 0, *, devices: int = 1, checkpoint: bool = False,
               have: Available | None = None, size: int | None = None) -> Plan:
    """The sub-batches a batch runs as: one when it fits, else the fewest that fit, all
    of one size (the last padded), so that every one runs the same compiled program.

    ``size`` asks for that sub-batch size (a resumed split run keeps its own); it is
    checked like any other. Raises ValueError when even a sub-batch of one run per
    device does not fit, or when the host part alone does not.
    """
    have = available() if have is None else have
    host = host_bytes(B, N, n, K, M, checkpoint)
    # linear in the runs (whether every trial records is the whole batch's choice, which
    # its sub-batches keep); per device ceil(b / devices) of them
    per_run = device_bytes(1, N, n, M, record=records_every_trial(B, N, n, M))

    def room(b: int) -> bool:
        if have.shared is not None:
            return host + per_run * b <= have.shared
        return (have.host is None or host <= have.host) and (
            have.device is None or per_run * math.ceil(b / devices) <= have.device)

    if size is not None:
        if not room(size):
            raise ValueError(f"resume_from: the checkpoint's sub-batches of {size} runs need about "
                             f"{_gib(host + per_run * size)} GiB of memory now; more than is available")
        return Plan(size, math.ceil(B / size))
    if room(B):
        return Plan(B, 1)
    if have.shared is not None:
        fit = (have.shared - host) // per_run
    else:
        fit = B if have.device is None else (have.device // per_run) * devices
    fit = min(int(fit) // devices * devices, B)
    if fit < devices or not room(fit):
        if have.shared is not None:
            need, total, where = host + per_run * devices, have.shared, ""
        elif have.host is not None and host > have.host:
            need, total, where = host, have.host, " on the host"
        else:
            need, total, where = per_run, have.device, " per device"
        raise ValueError(
            f"batch: {B} runs x {N + 1} samples need about {_gib(need)} GiB of memory, {_gib(total)} GiB are "
            f"available{where} (the results on the host alone take {_gib(host)} GiB, however the batch is split; "
            "use fewer runs, a larger dt, or fewer saved trajectories)")
    count = math.ceil(B / fit)
    return Plan(math.ceil(math.ceil(B / count) / devices) * devices, count)


def check_memory(B: int, N: int, n: int, K: int, M: int = 0) -> None:
    """Raise ValueError when the run would not fit in the available memory, even as a
    sequence of sub-batches (:func:`plan_batch`)."""
    plan_batch(B, N, n, K, M)
