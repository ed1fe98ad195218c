"""The fault-injection matrix (scripts/fault_matrix.py) against the real CLIs: kills, bad values, read-only dirs.

CI runs every case except the few that only repeat, more slowly, what a case here or a unit test in this
folder already shows (marked below); `python scripts/fault_matrix.py` runs them all.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("fault_matrix", REPO / "scripts" / "fault_matrix.py")
fault_matrix = sys.modules.setdefault("fault_matrix", importlib.util.module_from_spec(_spec))
_spec.loader.exec_module(fault_matrix)

# Cases that only repeat, more slowly, what a faster case or a unit test here already shows: the overwrite
# rule and an edited batch line (test_out_dir_policy), stale-temp removal of a killed batch job (the same
# clean_stale as the curate kill below), a truncated or malicious checkpoint and an empty shard folder
# (test_checkpoint_safety, test_data_safety), a damaged export (loaded by the same code as the demo); the
# injections into the app, an export and a shard (test_trust_boundary, tests/app/test_app_security), the
# batch and training locks (the sample lock below and test_data_promises), NaN trajectories (test_data_promises).
NOT_IN_CI = {"sample rerun into its own output", "batch: job killed mid-way leaves a .partial",
             "batch: edited job line (same id) is redone", "train resume from a half-written checkpoint",
             "train ckpt_path=malicious pickle", "train on an empty shard folder",
             "sample ckpt= export with a truncated weight file", "app more settings: ~scene +scene._target_=os.system",
             "sample ckpt= export whose md3d.json holds a _target_", "shards: meta.json holding a _target_",
             "two batch runs into one folder at once", "two train.py runs into one run folder at once",
             "sample trajectory file with NaN / inf"}
CASES = [c for c in fault_matrix.CASES if c.name not in NOT_IN_CI]


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return tmp_path_factory.mktemp("fault_matrix")


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
@pytest.mark.slow
def test_fault_case(case, root):
    observed, ok = fault_matrix.run_case(case, root)
    assert ok, f"{case.name}: expected {case.expected}; observed {observed}"
