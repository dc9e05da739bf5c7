"""Checkpoints of a job: the loop state saved after each iteration, and resuming from it.

``checkpoint.npz`` holds :meth:`jilc.engine.LoopState.to_dict` and a fingerprint of
the config that wrote it; a resume with another config is refused.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from ..results.atomic import atomic_write_bytes
from .errors import ConfigError

__all__ = ["CHECKPOINT", "fingerprint", "save", "load"]

CHECKPOINT = "checkpoint.npz"
_NOT_FINGERPRINTED = ("output", "resume", "hydra")  # keys that do not change the numbers


def fingerprint(cfg: dict) -> str:
    """The part of a config that fixes the numbers (a checkpoint must match it)."""
    return json.dumps({k: v for k, v in cfg.items() if k not in _NOT_FINGERPRINTED}, sort_keys=True)


def save(path, state: dict, fp: str) -> None:
    """Write the loop state ``state`` and the fingerprint ``fp`` to ``path``, atomically."""
    buf = io.BytesIO()
    np.savez(buf, fingerprint=np.asarray(fp), **{k: np.asarray(v) for k, v in state.items()})
    atomic_write_bytes(path, buf.getvalue())


def load(path, fp: str) -> dict:
    """The loop state saved at ``path``; a ConfigError if another config (``fp``) wrote it."""
    path = Path(path)
    with np.load(path, allow_pickle=False) as z:
        state = {k: z[k] for k in z.files}
    if str(state.pop("fingerprint")) != fp:
        raise ConfigError(f"resume: {path} was written by a different config; "
                          "remove it or rerun with the config that wrote it")
    return state
