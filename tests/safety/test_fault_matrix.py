"""The fault-injection matrix (scripts/fault_matrix.py) against the real CLIs: kills, bad values, read-only dirs.

CI runs every case except the few that only repeat, more slowly, what a case here or a unit test in this
folder already shows (marked below); `python scripts/fault_matrix.py` runs them all.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("fault_matrix", REPO / "scripts" / "fault_matrix.py")
fault_matrix = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fault_matrix)

# Slow cases shown elsewhere: the overwrite rule (test_out_dir_policy), stale-temp removal of a killed
# process (test_out_dir_policy; the batch kill below it is the same helper), a truncated checkpoint
# (test_checkpoint_safety), the malicious pickle (test_checkpoint_safety, in-process).
NOT_IN_CI = {"sample rerun into its own output", "batch: job killed mid-way leaves a .partial",
             "train resume from a half-written checkpoint", "train ckpt_path=malicious pickle"}
CASES = [c for c in fault_matrix.CASES if c.name not in NOT_IN_CI]


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return tmp_path_factory.mktemp("fault_matrix")


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_fault_case(case, root):
    observed, ok = fault_matrix.run_case(case, root)
    assert ok, f"{case.name}: expected {case.expected}; observed {observed}"
