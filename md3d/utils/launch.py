"""Which process of a (possibly multi-process) run is the one the user launched.

Lightning's DDP / FSDP / DeepSpeed launcher starts `train.py` again for every further local rank, with
`LOCAL_RANK` (and `NODE_RANK`, ...) set; torchrun and SLURM start every rank themselves with `RANK` /
`SLURM_PROCID`. Checks and writes that belong to the run as a whole (the run folder's checks and marker)
happen once, in the launching process: global rank 0, or a process no launcher started.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

# Environment variables that give a process's rank, by the launchers that set them; any non-zero one means
# the process is one of the ranks a launcher started, not the one the user launched.
RANK_VARIABLES = ("RANK", "LOCAL_RANK", "NODE_RANK", "GROUP_RANK", "SLURM_PROCID")


def is_launching_process(env: Mapping[str, str] | None = None) -> bool:
    """True for global rank 0 before (or without) a distributed launch, False for every other rank."""
    env = os.environ if env is None else env
    for var in RANK_VARIABLES:
        value = env.get(var, "").strip()
        if value and value != "0":
            return False
    return True
