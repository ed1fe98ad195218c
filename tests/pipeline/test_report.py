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
