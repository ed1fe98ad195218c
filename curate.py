"""Curate episodes into WebDataset shards: `python curate.py source=synthetic num_episodes=N seed=S out_dir=DIR`.

All settings: conf/curate.yaml (sources in conf/source/). The work is done in md3d.data.curation.runner.
"""

import hydra

from md3d.planning.config import register_schemas
from md3d.utils.cli import reports_errors, run_hydra

register_schemas()  # the planner and velocity groups compose against md3d.planning.PlannerConfig's schema


@hydra.main(version_base="1.3", config_path="conf", config_name="curate")
@reports_errors
def main(cfg) -> None:  # noqa: ANN001 - Hydra passes a DictConfig
    """Hydra entry point: hand the composed config to md3d.data.curation.runner."""
    from md3d.data.curation.runner import run_curation

    run_curation(cfg)


if __name__ == "__main__":
    run_hydra(main)
