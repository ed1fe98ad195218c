"""evaluate.py's typed configuration (md3d.eval.config.EvaluateConfig): the YAML's keys, no values of its own,
Hydra composes against it, and a bad key is one `error:` line with exit code 2."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import pytest

from md3d.errors import InputError

from .conftest import ROOT


def test_the_dataclass_keys_are_the_yaml_keys_and_hold_no_value(hydra_compose):
    from md3d.eval.config import EvaluateConfig, FVDSettings, evaluate_config
    from md3d.utils.typed import key_set

    composed = hydra_compose("evaluate", ["generated=g", "reference=r"])
    assert key_set(EvaluateConfig) == set(composed) and key_set(FVDSettings) == set(composed.fvd)
    for cls in (EvaluateConfig, FVDSettings):
        assert all(f.default is dataclasses.MISSING for f in dataclasses.fields(cls))
    cfg = evaluate_config(composed)
    assert cfg.fvd.batch_size == composed.fvd.batch_size and cfg.tracker["_target_"].startswith("md3d.eval.")


@pytest.mark.parametrize(("override", "match"), [("against=plans", "against: expected one of"),
                                                 ("min_frames=0", "min_frames"), ("+colour=red", "colour")])
def test_a_refused_value_or_unknown_key_is_an_input_error(override, match, hydra_compose):
    from md3d.eval.config import evaluate_config

    with pytest.raises(InputError, match=match):
        evaluate_config(hydra_compose("evaluate", ["generated=g", "reference=r", override]))


def test_a_mistyped_value_fails_while_hydra_composes(hydra_compose):
    from hydra.errors import ConfigCompositionException

    with pytest.raises(ConfigCompositionException, match=r"fvd\.batch_size"):
        hydra_compose("evaluate", ["generated=g", "reference=r", "fvd.batch_size=four"])


@pytest.mark.parametrize(("override", "key"), [("fvd.batch_size=four", "fvd.batch_size"),
                                               ("include_reference=maybe", "include_reference")])
def test_evaluate_py_refuses_a_mistyped_key_in_one_line(override, key, tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "evaluate.py", "generated=g", "reference=r", override, f"out_dir={out}"],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: config: ") and key in lines[0]
    assert not out.exists()
