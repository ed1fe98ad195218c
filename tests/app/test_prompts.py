"""Issue 22: the app's "add to the object" / "remove from the object" click modes and the mask they redraw."""

from __future__ import annotations

import json

import numpy as np


def test_add_and_remove_modes_append_object_points():
    from md3d.app.ui import ADD_MODE, REMOVE_MODE, add_click, mark_clicks

    clicks = add_click(json.dumps({"object": [5, 6]}), ADD_MODE, 0.1, 10, 12)
    clicks = add_click(json.dumps(clicks), REMOVE_MODE, 0.1, 20, 22)
    assert clicks == {"object": [5, 6], "object_points": [[10.0, 12.0, 1], [20.0, 22.0, 0]]}
    image = np.zeros((40, 40, 3), np.uint8)
    marked = mark_clicks(image, clicks)
    assert marked[12, 10].any() and marked[22, 20].sum() == 0 and marked[22, 21].sum() == 0  # black mark
    assert (marked != image).any()


def test_session_passes_prompts_to_the_run_and_redraws_the_mask(tmp_path):
    from md3d.app.session import AppSession, demo_choices, overrides
    from md3d.data.synthetic.world import demo_scene

    rgb, choices = demo_choices()
    demo = demo_scene()
    session = AppSession(tmp_path, demo_ckpt="null")
    first = session.mask_preview(choices)
    np.testing.assert_array_equal(first, session.mask_preview(choices))
    assert first.shape == rgb.shape[:2] and first.any()
    table = np.argwhere(~first & (np.asarray(demo.depth) > 0))[0]
    u, v = int(table[1]), int(table[0])
    inside = np.argwhere(first)
    iu, iv = int(inside[len(inside) // 2][1]), int(inside[len(inside) // 2][0])
    choices.clicks = {**choices.clicks, "object_points": [[iu, iv, 1], [u, v, 0]]}
    again = session.mask_preview(choices)
    assert again[iv, iu] and not again[v, u]
    args = overrides(choices, tmp_path)
    assert f"object_points=[[{iu},{iv},1],[{u},{v},0]]" in args
    choices.source = "vggt"
    assert session.mask_preview(choices) is None  # a network's 3D: the mask comes with Generate
