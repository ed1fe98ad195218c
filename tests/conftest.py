"""Fixtures shared by every test package: Hydra composition of the configs in conf/."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import pytest

CONF = Path(__file__).resolve().parents[1] / "conf"


def pytest_configure(config: pytest.Config) -> None:
    """Each test process (every pytest-xdist worker) gets its own Gradio file cache, removed at exit: Gradio
    names a cached file by its content's hash and saves an array's copy in place, so app servers sharing one
    cache could rewrite a file under each other's download."""
    cache = tempfile.mkdtemp(prefix="md3d-test-gradio-")
    os.environ["GRADIO_TEMP_DIR"] = cache
    config.add_cleanup(lambda: shutil.rmtree(cache, ignore_errors=True))


def compose_config(name: str, overrides: Sequence[str] = (), group: str | None = None,
                   hydra: bool = False) -> Any:
    """`conf/<name>.yaml` (or `conf/<group>/<name>.yaml` on its own) composed with `overrides`, as its entry
    point would compose it; `hydra=True` keeps the `hydra:` node (launchers, run folders)."""
    from hydra import compose, initialize_config_dir

    from md3d.eval.config import register_schemas as register_evaluate
    from md3d.pipeline.config import register_schemas

    register_schemas()  # the typed configs' schemas the YAML names in its defaults lists
    register_evaluate()
    with initialize_config_dir(config_dir=str(CONF / group if group else CONF), version_base="1.3"):
        return compose(config_name=name, overrides=list(overrides), return_hydra_config=hydra)


@pytest.fixture(scope="session")
def hydra_compose() -> Callable[..., Any]:
    """`compose_config`: `hydra_compose("train", ["backbone=svd_tiny"])`."""
    return compose_config
