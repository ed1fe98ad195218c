"""The launching process of a multi-process run: the run folder's checks and marker belong to it alone."""

from __future__ import annotations

import pytest

from md3d.utils.launch import is_launching_process


@pytest.mark.parametrize(("env", "launching"), [
    ({}, True),                                          # python train.py: before any launch
    ({"LOCAL_RANK": "0", "NODE_RANK": "0"}, True),       # Lightning's parent process after it set its own rank
    ({"LOCAL_RANK": "1", "NODE_RANK": "0"}, False),      # a rank Lightning started again
    ({"LOCAL_RANK": "0", "NODE_RANK": "1"}, False),      # the first process of a second node
    ({"RANK": "0", "LOCAL_RANK": "0"}, True),            # torchrun's rank 0
    ({"RANK": "3", "LOCAL_RANK": "1"}, False),
    ({"SLURM_PROCID": "2"}, False),
])
def test_only_global_rank_zero_is_the_launching_process(env, launching):
    assert is_launching_process(env) is launching
