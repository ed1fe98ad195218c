"""Generate a manipulation video from an image, an instruction and clicks (no arguments: the built-in demo).

    python sample.py
    python sample.py image=IMG prompt="put the carrot on the plate" object=[u,v] target=[u,v] gripper=[u,v] \
        scene=depth scene.depth=DEPTH scene.intrinsics=[fx,fy,cx,cy]
    python sample.py batch=jobs.jsonl out_dir=DIR

All settings: conf/sample.yaml. The work is done in md3d.pipeline.
"""

import hydra

from md3d.pipeline.config import register_schemas
from md3d.utils.cli import run_hydra

register_schemas()  # conf/sample.yaml composes against md3d.pipeline.config.SampleConfig's schema


@hydra.main(version_base="1.3", config_path="conf", config_name="sample")
def main(cfg) -> None:
    """Hydra entry point: hand the composed config to md3d.pipeline."""
    from md3d.pipeline.cli import main as run

    run(cfg)


if __name__ == "__main__":
    run_hydra(main)
