"""DeepSpeed (pip install -e .[deepspeed]): frozen weights left out of checkpoints, resume from client state.

Lightning's DeepSpeedStrategy needs CUDA; tests/train/ds_worker.py makes the same DeepSpeed engine calls on
CPU (gloo, ZeRO-2), in its own process.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.multiprocess


@pytest.mark.multiprocess
def test_zero2_checkpoint_holds_only_trainable_weights_and_resumes(tmp_path):
    pytest.importorskip("deepspeed")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
           "OMP_NUM_THREADS": "1", "MASTER_PORT": str(29700 + os.getpid() % 200)}
    proc = subprocess.run([sys.executable, str(ROOT / "tests" / "train" / "ds_worker.py"), str(tmp_path)],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-4000:]
    res = json.loads((tmp_path / "result.json").read_text())
    assert res["saved"] == res["trainable"] and len(res["saved"]) < res["total"]  # no frozen VAE / CLIP / UNet
    assert res["weights_restored"] and res["ema_restored"] and not res["client_has_state_dict"]


def test_trainer_deepspeed_without_the_package_is_one_clear_error(monkeypatch, hydra_compose):
    import importlib.util

    from md3d.errors import InputError
    from md3d.models.training import check_strategy_installed

    cfg = hydra_compose("train", ["trainer=deepspeed"])
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "deepspeed" else real(name, *a))
    with pytest.raises(InputError, match=r"pip install -e \.\[deepspeed\]"):
        check_strategy_installed(cfg)
    check_strategy_installed(hydra_compose("train", ["trainer=ddp"]))  # no DeepSpeed needed
