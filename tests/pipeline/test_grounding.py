"""Object and target found from the instruction: colour / shape words on the segmented objects (no weights),
Qwen-VL boxes through the curation's loading path (a tiny random model), and the error naming both ways."""

from __future__ import annotations

import numpy as np
import pytest

from md3d.errors import InputError
from md3d.perception.grounding import Phrase, colour_name, ground_clicks, split_instruction

from .sample_helpers import REPO, compose_cfg

CLUTTER = REPO.parent / "shared" / "data" / "real_clutter" / "ocid_20180824-131651"


def _demo():
    from md3d.data.synthetic.world import demo_scene

    demo = demo_scene()
    return demo, {"_target_": "md3d.perception.sources.SyntheticSource", "depth": demo.depth, "K": demo.K}


def test_the_instruction_is_split_into_object_and_target_words():
    assert split_instruction("put the red cube in the blue bowl") == ("red cube", "blue bowl")
    assert split_instruction("Pick up the green block and place it next to the cup.") == ("green block", "cup")
    banana = Phrase.parse("banana")
    assert banana.colours == ("yellow",) and Phrase.parse("plate").flat is True
    assert not Phrase.parse("thing").usable
    assert [colour_name(np.array(c)) for c in ((200, 30, 30), (40, 60, 200), (230, 220, 40), (20, 20, 20))] == \
        ["red", "blue", "yellow", "black"]


def test_the_demo_scene_is_grounded_from_its_instruction_alone():
    demo, scene = _demo()
    clicks, notes = ground_clicks(demo.rgb, scene, demo.instruction, {}, "words")
    mask_of = lambda part: demo.instance == demo.instance[int(demo.clicks[part][1]), int(demo.clicks[part][0])]  # noqa: E731
    for part in ("object", "target"):  # the found click lies on the same object as the scene's own click
        u, v = clicks[part]
        assert mask_of(part)[int(v), int(u)], (part, clicks[part], demo.clicks[part])
    assert clicks["gripper_height"] > 0 and any("gripper: not given" in n for n in notes)


def test_sample_config_with_a_prompt_alone_runs_the_demo_scene_grounded(capsys):
    from md3d.pipeline.inputs import inputs_from_config

    inputs = inputs_from_config(compose_cfg('prompt="put the red cube in the blue bowl"'))
    assert inputs.clicks.object is not None and inputs.notes
    assert "grounding=words" in capsys.readouterr().err
    with pytest.raises(InputError, match="grounding=words.*grounding=qwen"):  # nothing to match: both ways named
        inputs_from_config(compose_cfg('prompt="put the thing over there"'))
    with pytest.raises(InputError, match="a click \\[u, v\\] is required.*grounding=qwen"):
        inputs_from_config(compose_cfg('prompt="put the red cube in the blue bowl"', "grounding=none"))


def _grounded_labels(frame, prompt: str) -> tuple[dict[str, int], np.ndarray]:
    """Ground `prompt` on a real_clutter frame by words: the label under the object and target clicks, and
    the frame's label map (skips when the real data is absent)."""
    from PIL import Image

    from md3d.io import read_image

    if not (frame / "depth.npy").is_file():
        pytest.skip(f"real data not present ({frame})")
    labels = np.asarray(Image.open(frame / "labels.png"))
    scene = {"_target_": "md3d.perception.sources.DepthSource", "depth": str(frame / "depth.npy"),
             "intrinsics": str(frame / "K.json")}
    clicks, _ = ground_clicks(read_image(frame / "color.png"), scene, prompt, {}, "words")
    return {p: int(labels[int(clicks[p][1]), int(clicks[p][0])]) for p in ("object", "target")}, labels


def test_a_real_frame_is_grounded_from_colour_words():
    found, _ = _grounded_labels(CLUTTER, "put the yellow ball next to the red ball")
    assert found == {"object": 8, "target": 1}  # the tennis ball and the red ball of the frame's labels


def test_the_banana_and_the_wooden_block_of_a_real_ycb_frame_are_found():
    frame = CLUTTER.parent / "ycbv0002_000001"  # labels: 5 mustard bottle, 10 banana, 16 wood block, ...
    found, labels = _grounded_labels(frame, "put the banana on the wooden block")
    # the banana, not the as yellow mustard bottle beside it (its footprint is long); the block by its colour
    assert found == {"object": 10, "target": 16}
    from md3d.pipeline.inputs import inputs_from_config  # sample.py image=IMG prompt=... with no click at all

    cfg = compose_cfg(f"image={frame / 'color.png'}", 'prompt="put the banana on the wooden block"', "scene=depth",
                      f"scene.depth={frame / 'depth.npy'}", f"scene.intrinsics={frame / 'K.json'}")
    inputs = inputs_from_config(cfg)
    assert labels[int(inputs.clicks.object[1]), int(inputs.clicks.object[0])] == 10


def test_qwen_grounding_runs_the_curations_model_path(tmp_path):
    from md3d.pipeline.inputs import qwen_box_finder
    from tests.bridge.test_qwen_grounding import tiny_qwen as make_tiny  # the curation's tiny Qwen2-VL

    model_dir = make_tiny.__wrapped__(_Factory(tmp_path))
    demo, scene = _demo()
    try:
        clicks, notes = ground_clicks(demo.rgb, scene, demo.instruction, {}, "qwen",
                                      box_finder=qwen_box_finder(model_dir))
    except InputError as exc:  # a random model answers no box: said in one line naming both ways
        assert "Qwen-VL found no 'red cube'" in str(exc) and "grounding=words" in str(exc)
    else:
        assert clicks["object"] is not None and notes
    with pytest.raises(InputError, match="grounding_model=DIR"):
        ground_clicks(demo.rgb, scene, demo.instruction, {}, "qwen")


class _Factory:
    """tmp_path_factory's mktemp for calling the module-scoped fixture's function directly."""

    def __init__(self, root):
        self.root = root

    def mktemp(self, name):
        path = self.root / name
        path.mkdir()
        return path
