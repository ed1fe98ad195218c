"""Train a trajectory-conditioned video backbone: `python train.py experiment=smoke_svd` (see conf/train.yaml)."""

import hydra

from md3d.models.config import register_schemas
from md3d.utils.cli import register_resolvers, reports_errors, run_hydra

register_resolvers()  # conf/train.yaml's hydra.run.dir resumes into the checkpoint's own run folder
register_schemas()  # the backbone and planner groups compose against their typed configs' schemas


@hydra.main(config_path="conf", config_name="train", version_base="1.3")
@reports_errors
def main(cfg) -> None:  # noqa: ANN001 - Hydra passes a DictConfig
    """Hydra entry point: all logic lives in md3d.models.training."""
    from md3d.models.training import run_training

    out = run_training(cfg)
    if out["is_global_zero"]:
        print(f"run folder: {out['run_dir']}\nexport: {out['export']}\nlast checkpoint: {out['last_ckpt']}")


if __name__ == "__main__":
    run_hydra(main)
