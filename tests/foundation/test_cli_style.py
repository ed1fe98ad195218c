"""One command-line style for the four scripts and every `python -m` tool: key=value settings, `--help` opening
with the same usage line, one `error:` line and exit 2 for a bad argument."""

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
SCRIPTS = ("train.py", "sample.py", "evaluate.py", "curate.py")
HEAVY = {"md3d.models.vae_pretrain"}  # its package imports Lightning before the arguments are read
# Every command as (its name in usage lines, its argv after the interpreter).
COMMANDS = [pytest.param(f"python -m {m}", ["-m", m], id=m, marks=[pytest.mark.slow] if m in HEAVY else [])
            for m in ENTRY_POINTS] + [pytest.param(f"python {s}", [s], id=s) for s in SCRIPTS]


def run_command(argv: list[str], tmp_path: Path) -> subprocess.CompletedProcess:
    """The command run in an empty folder `tmp_path/cwd` (a script by its path in the repository)."""
    (tmp_path / "cwd").mkdir()
    (tmp_path / "home").mkdir()
    env = {"PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin", "HOME": str(tmp_path / "home")}
    argv = [str(ROOT / a) if a in SCRIPTS else a for a in argv]
    return subprocess.run([sys.executable, *argv], cwd=tmp_path / "cwd", env=env, capture_output=True, text=True,
                          timeout=300)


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


@pytest.mark.parametrize("prog, argv", COMMANDS)
def test_help_starts_with_the_usage_line(prog, argv, tmp_path):
    done = run_command([*argv, "--help"], tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f"usage: {prog} [key=value ...]\n"), done.stdout[:200]


@pytest.mark.parametrize("prog, argv", COMMANDS)
def test_an_unknown_key_is_one_error_line_and_exit_2(prog, argv, tmp_path):
    done = run_command([*argv, "no_such_key=3"], tmp_path)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "'no_such_key'" in lines[0], done.stderr
    assert list((tmp_path / "cwd").iterdir()) == []  # nothing written


@pytest.mark.slow
@pytest.mark.parametrize("prog, argv", COMMANDS)
def test_every_command_refuses_a_flag_in_one_line(prog, argv, tmp_path):
    done = run_command([*argv, "--frames", "3"], tmp_path)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "key=value" in lines[0], done.stderr
