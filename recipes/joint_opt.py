"""Main job: offline data collection (the joint-optimisation loop builds on this).

Run ``python recipes/joint_opt.py task=pendulum seed=0``.
"""

from __future__ import annotations

from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from iwvi.data import collect_offline_dataset, describe_dataset, save_dataset, split_tasks
from iwvi.tasks import make_family


@hydra.main(config_path="config", config_name="joint_opt", version_base="1.3")
def main(cfg: DictConfig) -> None:
    torch.set_num_threads(1)
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    family = make_family(cfg.task, variant=cfg.variant)
    data = collect_offline_dataset(
        family,
        num_tasks=cfg.data.num_tasks,
        num_transitions=cfg.data.num_transitions,
        seed=cfg.seed,
        device=cfg.device,
    )
    train, valid = split_tasks(data, cfg.data.num_validation)
    path = save_dataset(
        data,
        run_dir / "offline_data",
        info={"task": cfg.task, "variant": cfg.variant, "seed": cfg.seed},
    )
    print(describe_dataset(data))
    print(f"  split: {train.batch_size[0]} training tasks, {valid.batch_size[0]} validation tasks")
    print(f"saved to {path}")


if __name__ == "__main__":
    main()
