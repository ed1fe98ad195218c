"""A real browser: scripts/app_screenshot.sh opens the app and a report.html in headless Chromium (skipped
where no Chromium is installed, as on CI)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]


def _browser() -> str | None:
    sys.path.insert(0, str(REPO / "scripts"))
    try:
        from browser_shot import browser
    finally:
        sys.path.pop(0)
    return browser()


@pytest.mark.skipif(_browser() is None, reason="no chromium installed (Debian: apt-get install -y chromium)")
def test_app_and_report_screenshots_in_headless_chromium(tmp_path):
    pytest.importorskip("websockets")
    from PIL import Image

    env = {**os.environ, "MD3D_SHOT_ARGS": "demo_frames=7 demo_steps=1", "OMP_NUM_THREADS": "1",
           "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    res = subprocess.run(["bash", str(REPO / "scripts" / "app_screenshot.sh"), str(tmp_path), sys.executable],
                         cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    for name, min_height in (("app.png", 1500), ("report.png", 1000)):
        image = np.asarray(Image.open(tmp_path / name).convert("RGB"))
        assert image.shape[0] >= min_height, name  # the whole page, not just the first screen
        assert image.std() > 20, f"{name} looks blank"
