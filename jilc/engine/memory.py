"""How much memory a batch needs, and the refusal of one that does not fit."""

from __future__ import annotations

__all__ = ["memory_estimate", "available_memory", "check_memory"]


def memory_estimate(B: int, N: int, n: int, K: int, M: int = 0) -> int:
    """Bytes a run of B runs on N+1 samples needs at its peak (float64), roughly.

    The feed-forward lives on the sample grid: u_k and u_{k+1} are (N+1, B, n) each
    on device during a trial; at the end the results' u and q are on the host while
    u and the recorded positions are on device (four grids; measured at B = 4096,
    dt = 1e-3: 2.8 GB with 0.6 GB per grid). Histories are (B, K, n); saved
    trajectories (B, K, M, n) and the last trial's positions on the host.
    """
    grid = 8 * (N + 1) * B * n
    return 4 * grid + 8 * B * K * (2 * n + 4) + (8 * B * K * M * n + grid if M else 0)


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


def check_memory(B: int, N: int, n: int, K: int, M: int = 0) -> None:
    """Raise ValueError when the run would not fit in the available memory."""
    need, have = memory_estimate(B, N, n, K, M), available_memory()
    if have is not None and need > have:
        raise ValueError(
            f"batch: {B} runs x {N + 1} samples need about {need / 2**30:.1f} GiB of memory, "
            f"{have / 2**30:.1f} GiB are available (use fewer runs, a larger dt, or fewer saved trajectories)"
        )
