"""report.html is one self-contained page: no external resources, the data and every video frame inline."""

import json
import re

import numpy as np

from md3d.viz.report import build_report_html, scene_payload


def test_report_is_self_contained_and_carries_the_scene():
    occ = np.zeros((8, 8, 8), bool)
    occ[2:4, 2:4, 2:4] = True
    obj = np.zeros_like(occ)
    obj[2, 2, 2] = True
    path = np.stack([np.linspace(0, 0.1, 5)] * 3, axis=1)
    scene = scene_payload(occ, [0, 0, 0], 0.01, {"gripper": path, "object": path, "initial approach": path},
                          {"grasp": [0.0, 0.0, 0.0]}, object_voxels=obj)
    frames = np.random.default_rng(0).integers(0, 255, (5, 16, 16, 3), dtype=np.uint8)
    page = build_report_html(title="t <x>", videos={"video": frames}, scene=scene, timings={"planning": 0.5},
                             settings="seed: 1", info={"prompt": "put it"})
    assert "t &lt;x&gt;" in page
    assert not re.search(r"""(src|href)=["']?(https?:)?//""", page)  # no CDN or remote resource
    data = json.loads(re.search(r'<script id="data" type="application/json">(.*?)</script>', page, re.S).group(1))
    assert len(data["videos"]["video"]) == 5 and data["videos"]["video"][0].startswith("data:image/jpeg;base64,")
    assert len(data["scene"]["voxels"]) == 7 and len(data["scene"]["object_voxels"]) == 1
    assert np.allclose(data["scene"]["paths"]["gripper"], np.round(path, 4))
    assert data["frames"] == 5


def test_viewer_script_runs(tmp_path):
    """Execute the page's script under node with a recording 2D context: it draws voxels, paths and markers."""
    import shutil
    import subprocess

    import pytest

    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed; the viewer script cannot be executed here")
    occ = np.zeros((6, 6, 6), bool)
    occ[:, 4:, :] = True
    path = np.stack([np.linspace(0, 0.05, 4), np.full(4, 0.01), np.linspace(0.02, 0.05, 4)], axis=1)
    page = build_report_html(title="t", videos={"video": np.zeros((4, 8, 8, 3), np.uint8)},
                             scene=scene_payload(occ, [0, 0, 0], 0.01, {"gripper": path, "optimized approach": path},
                                                 {"grasp": [0.0, 0.0, 0.03]}),
                             timings={}, settings="")
    script = re.search(r"<script>(.*?)</script>", page, re.S).group(1)
    data = re.search(r'<script id="data" type="application/json">(.*?)</script>', page, re.S).group(1)
    harness = """
const ops = {rect: 0, line: 0, dot: 0}; let path = 0;
const ctx = {clearRect() {}, beginPath() {}, moveTo() {}, lineTo() {}, setLineDash() {}, fillText() {},
  stroke() { ops.line++; }, arc() {}, fill() { ops.dot++; }, fillRect() { ops.rect++; }};
const els = {};
const el = id => els[id] || (els[id] = {dataset: {}, width: 640, height: 480, getContext: () => ctx,
  setPointerCapture() {}});
el('data').textContent = DATA;
const img = {dataset: {video: 'video'}};
global.document = {getElementById: el, querySelectorAll: () => [img]};
let tick = null; global.setInterval = f => { tick = f; };
""" + script + """
tick(); tick();
els.view.onpointerdown({clientX: 0, clientY: 0, pointerId: 1}); els.view.onpointermove({clientX: 9, clientY: 4});
console.log(JSON.stringify({ops, label: els.flabel.textContent, src: img.src.slice(0, 22)}));
"""
    js = tmp_path / "viewer.js"
    js.write_text("const DATA = " + json.dumps(data) + ";\n" + harness)
    out = json.loads(subprocess.run([node, str(js)], capture_output=True, text=True, check=True).stdout)
    assert out["label"] == "3 / 4" and out["src"] == "data:image/jpeg;base64"
    assert out["ops"]["rect"] > 0 and out["ops"]["line"] > 0 and out["ops"]["dot"] > 0
