"""CLI: `python -m md3d.perception image=IMG scene=depth scene.depth=D ... out_dir=DIR` (conf/perception.yaml)."""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from md3d.utils.cli import reports_errors, run_hydra

PERCEPTION_KIND = "perception"  # out_dir marker kind (md3d.utils.atomic's shared out_dir policy)


@reports_errors
def run(cfg: DictConfig) -> None:
    """Perceive the scene of `cfg.image` and write every output into `cfg.out_dir` (atomically, as one folder);
    the composed config is typed first (md3d.perception.config.PerceptionCommand)."""
    from md3d.io import read_image
    from md3d.perception import save_scene
    from md3d.perception.config import perceive_from_config, perception_command
    from md3d.utils.atomic import atomic_dir, prepare_out_dir
    from md3d.utils.limits import check_grid_shape

    command = perception_command(cfg)
    config = command.perception
    prepare_out_dir(command.out_dir, PERCEPTION_KIND, overwrite=command.overwrite)
    check_grid_shape(config.grid.shape, config.limits)
    image = read_image(config.image, config.limits)
    scene = perceive_from_config(config, image)
    with atomic_dir(command.out_dir, kind=PERCEPTION_KIND) as tmp:
        save_scene(scene, tmp, image)
    unit = "m" if scene.metric else "(up to scale)"
    print(f"object centre {scene.object_centre.round(3).tolist()} {unit}, radius {scene.object_radius:.3f}")
    print(f"place point {scene.place_point.round(3).tolist()}, gripper start {scene.gripper_start.round(3).tolist()}")
    print(f"occupancy {scene.grid.shape} voxel {scene.grid.voxel_size:.4f}: {int(scene.grid.occupied.sum())} occupied")
    print(f"wrote {command.out_dir}")


@hydra.main(config_path="../../conf", config_name="perception", version_base=None)
def main(cfg: DictConfig) -> None:
    """Hydra entry point."""
    run(cfg)


if __name__ == "__main__":
    from md3d.perception.config import register_schemas

    register_schemas()  # conf/perception.yaml composes against PerceptionCommand's schema
    run_hydra(main)
