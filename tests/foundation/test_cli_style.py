"""One command-line style for every `python -m` tool: key=value settings, `--help`, one `error:` line."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from md3d.utils.cli import parse_overrides

ROOT = Path(__file__).resolve().parents[2]
ENTRY_POINTS = ("md3d.app", "md3d.perception", "md3d.planning.demo", "md3d.pipeline.jit", "md3d.models.vae_pretrain",
                "md3d.eval.generate", "md3d.eval.diagnose", "md3d.eval.results_doc", "md3d.viz.curation")


@dataclass
class Options:
    shards: str = field(default="???", metadata={"help": "a folder"})
    count: int = field(default=8, metadata={"help": "how many"})
    names: list[str] = field(default_factory=lambda: ["a"])
    out: str | None = None


def test_key_value_settings_over_the_defaults():
    got = parse_overrides(["shards=s", "count=3", "names=[x,y]"], Options(), "tool", "About.")
    assert got == Options(shards="s", count=3, names=["x", "y"], out=None)


def test_help_lists_every_key_with_its_default(capsys):
    with pytest.raises(SystemExit) as exc:
        parse_overrides(["--help"], Options(), "tool", "About.")
    out = capsys.readouterr().out
    assert exc.value.code == 0 and "usage: tool [key=value ...]" in out
    assert "count=8" in out and "how many" in out and "shards=???" in out


@pytest.mark.parametrize("argv, message", [
    (["count=3"], "error: tool: missing shards=..."),
    (["shards=s", "--count", "3"], "error: tool: expected key=value arguments (keys: shards, count, names, out), got '--count'"),
    (["shards=s", "size=3"], "error: tool: unknown key 'size' (keys: shards, count, names, out)"),
    (["shards=s", "count=many"], "error: config: Value 'many' of type 'str' could not be converted to Integer"),
])
def test_bad_arguments_are_one_line_and_exit_2(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        parse_overrides(argv, Options(), "tool", "About.")
    assert exc.value.code == 2 and capsys.readouterr().err.strip() == message


@pytest.mark.slow
@pytest.mark.parametrize("module", ENTRY_POINTS)
def test_every_entry_point_refuses_a_flag_in_one_line(module, tmp_path):
    env = {"PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    done = subprocess.run([sys.executable, "-m", module, "--frames", "3"], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "key=value" in lines[0], done.stderr
