"""Two-stage optimisation (Algorithm 1): plain VAE, then penalised SAC planning.

It is the joint trainer run for one outer iteration:

    python recipes/two_stage.py task=pendulum seed=0
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from common import run


@hydra.main(config_path="config", config_name="two_stage", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
