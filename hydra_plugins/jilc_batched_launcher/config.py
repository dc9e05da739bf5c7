"""``hydra/launcher=batched``: the launcher's config, registered in Hydra's ConfigStore."""

from dataclasses import dataclass
from typing import Optional

from hydra.core.config_store import ConfigStore


@dataclass
class BatchedLauncherConf:
    _target_: str = "hydra_plugins.jilc_batched_launcher.batched_launcher.BatchedLauncher"
    # the most runs in one engine call (null: as many as the memory check allows)
    max_runs: Optional[int] = None


ConfigStore.instance().store(group="hydra/launcher", name="batched", node=BatchedLauncherConf, provider="jilc")
