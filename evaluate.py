"""Evaluate generated videos against reference episodes: PSNR, SSIM, FVD, TrajError (see conf/evaluate.yaml)."""

import hydra
from omegaconf import DictConfig

from md3d.eval.config import register_schemas
from md3d.utils.cli import reports_errors, run_hydra

register_schemas()  # conf/evaluate.yaml composes against md3d.eval.config.EvaluateConfig's schema


@hydra.main(version_base="1.3", config_path="conf", config_name="evaluate")
@reports_errors
def main(cfg: DictConfig) -> None:
    """Run the evaluation described by `cfg` and write the report."""
    from md3d.eval.run import run

    run(cfg)


if __name__ == "__main__":
    run_hydra(main)
