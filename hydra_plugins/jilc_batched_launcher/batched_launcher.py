"""The batching launcher (Hydra plugin class; the work is in ``_launch``, imported when it runs)."""

from __future__ import annotations

from typing import Optional, Sequence

from hydra.core.utils import JobReturn
from hydra.plugins.launcher import Launcher
from hydra.types import HydraContext, TaskFunction
from omegaconf import DictConfig


class BatchedLauncher(Launcher):
    """Runs a multirun's jobs as few vmapped engine calls as their configs allow
    (jilc's ``python -m jilc -m ... hydra/launcher=batched``)."""

    def __init__(self, max_runs: Optional[int] = None) -> None:
        self.max_runs = max_runs
        self.config: Optional[DictConfig] = None
        self.task_function: Optional[TaskFunction] = None
        self.hydra_context: Optional[HydraContext] = None

    def setup(self, *, hydra_context: HydraContext, task_function: TaskFunction, config: DictConfig) -> None:
        self.config = config
        self.hydra_context = hydra_context
        self.task_function = task_function

    def launch(self, job_overrides: Sequence[Sequence[str]], initial_job_idx: int) -> Sequence[JobReturn]:
        from . import _launch

        return _launch.launch(self, job_overrides, initial_job_idx)
