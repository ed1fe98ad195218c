"""Network-backed adapters: VGGT post-processing (with a VGGT-shaped torch module), transformers depth models
and SAM (tiny random-initialised models saved and reloaded through the real loading code)."""

import numpy as np
import pytest
import torch

from md3d.errors import CheckpointError, PerceptionError
from md3d.geometry import scale_intrinsics
from md3d.perception.sources.vggt import (
    VGGTSource,
    intrinsics_from_pose_encoding,
    model_size,
    outputs_to_pointmap,
    preprocess,
)

from .conftest import render_box_on_table


class FakeVGGT(torch.nn.Module):
    """Returns VGGT-shaped outputs for a known scene rendered at the model resolution."""

    def __init__(self, depth: np.ndarray, K: np.ndarray):
        super().__init__()
        self.anchor = torch.nn.Parameter(torch.zeros(1))  # so the source can find the module's device
        self.depth, self.K = depth, K
        self.seen: tuple | None = None

    def forward(self, images: torch.Tensor) -> dict:
        s, _, h, w = images.shape
        self.seen = (tuple(images.shape), float(images.min()), float(images.max()))
        assert self.depth.shape == (h, w)
        fov_w = 2 * np.arctan((w / 2) / self.K[0, 0])
        fov_h = 2 * np.arctan((h / 2) / self.K[1, 1])
        pose = torch.tensor([0, 0, 0, 0, 0, 0, 1, fov_h, fov_w], dtype=torch.float32).reshape(1, 1, 9)
        conf = torch.linspace(1.0, 5.0, w).repeat(h, 1)  # confidence grows left to right
        depth = torch.from_numpy(self.depth).float()
        return {"depth": depth[None, None, ..., None], "depth_conf": conf[None, None], "pose_enc": pose}


def test_model_size_and_preprocess():
    assert model_size((480, 640)) == (392, 518)
    assert model_size((640, 480)) == (518, 392)
    x = preprocess(np.full((480, 640, 3), 255, np.uint8))
    assert tuple(x.shape) == (1, 3, 392, 518) and float(x.max()) == pytest.approx(1.0)


def test_pose_encoding_to_intrinsics():
    fov_h, fov_w = 2 * np.arctan(196 / 300.0), 2 * np.arctan(259 / 350.0)
    K = intrinsics_from_pose_encoding(np.array([0, 0, 0, 0, 0, 0, 1, fov_h, fov_w]), (392, 518))
    np.testing.assert_allclose(K, [[350.0, 0, 259.0], [0, 300.0, 196.0], [0, 0, 1]])
    with pytest.raises(PerceptionError, match="9 values"):
        intrinsics_from_pose_encoding(np.zeros(7), (10, 10))


def test_vggt_source_maps_the_model_resolution_back_to_the_image():
    H, W = 120, 160
    truth = render_box_on_table(W, H)
    h, w = model_size((H, W))
    K_model = scale_intrinsics(truth.K, w / W, h / H)
    K_model[0, 2], K_model[1, 2] = w / 2, h / 2  # VGGT's principal point: the image centre
    fake = FakeVGGT(render_box_on_table(w, h, K=K_model).depth, K_model)
    pm = VGGTSource(model=fake, conf_percentile=20.0, min_confidence=1.0)(truth.image)
    assert fake.seen[0] == (1, 3, h, w) and 0.0 <= fake.seen[1] and fake.seen[2] <= 1.0
    assert pm.points.shape == (H, W, 3) and not pm.metric
    np.testing.assert_allclose(pm.K, scale_intrinsics(K_model, W / w, H / h), rtol=1e-6)
    np.testing.assert_allclose(pm.K[:2, :2], truth.K[:2, :2], rtol=1e-6)
    # The lowest 20 % confidence (the left columns) is dropped.
    assert not pm.valid[:, : int(0.15 * W)].any() and pm.valid[:, int(0.3 * W) :].any()
    # Away from depth edges the unprojected points agree with the true scene.
    true_pts = truth.depth[..., None] * np.linalg.solve(truth.K, np.stack(
        [*np.meshgrid(np.arange(W), np.arange(H)), np.ones((H, W))], 0).reshape(3, -1)).T.reshape(H, W, 3)
    from scipy.ndimage import maximum_filter, minimum_filter

    labels = truth.image[..., 0]  # table, box and no-depth pixels have different colours
    edge = maximum_filter(labels, 5) != minimum_filter(labels, 5)
    check = ~edge & pm.valid & (truth.depth > 0)
    assert check.sum() > 0.4 * H * W
    err = np.linalg.norm(pm.points[check] - true_pts[check], axis=-1) / truth.depth[check]
    assert np.median(err) < 0.01 and np.percentile(err, 95) < 0.03


def test_vggt_outputs_with_wrong_shapes_are_a_perception_error():
    with pytest.raises(PerceptionError, match="lack"):
        outputs_to_pointmap({"depth": torch.zeros(1, 1, 4, 4, 1)}, (4, 4))
    bad = {"depth": torch.ones(1, 1, 4, 4), "depth_conf": torch.ones(1, 1, 4, 4), "pose_enc": torch.ones(1, 1, 9)}
    with pytest.raises(PerceptionError, match="unexpected shapes"):
        outputs_to_pointmap(bad, (4, 4))


def test_vggt_missing_checkpoint_or_package_says_how_to_install(tmp_path):
    image = np.zeros((28, 28, 3), np.uint8)
    with pytest.raises(CheckpointError, match="not found.*pip install git\\+https://github.com/facebookresearch/vggt"):
        VGGTSource(checkpoint=tmp_path / "nope")(image)
    try:
        import vggt  # noqa: F401
    except ImportError:
        with pytest.raises(CheckpointError, match="not installed"):
            VGGTSource(checkpoint=tmp_path)(image)


@pytest.fixture(scope="module")
def tiny_depth_anything(tmp_path_factory):
    from transformers import (
        DepthAnythingConfig,
        DepthAnythingForDepthEstimation,
        Dinov2Config,
        DPTImageProcessor,
    )

    backbone = Dinov2Config(
        hidden_size=32, num_hidden_layers=2, num_attention_heads=2, intermediate_size=64, patch_size=14,
        image_size=56, out_features=["stage1", "stage2"], reshape_hidden_states=False,
    )
    cfg = DepthAnythingConfig(
        backbone_config=backbone, neck_hidden_sizes=[16, 32], reassemble_factors=[2, 1], reassemble_hidden_size=32,
        fusion_hidden_size=16, head_hidden_size=8, depth_estimation_type="metric", max_depth=10,
    )
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("depth_anything")
    DepthAnythingForDepthEstimation(cfg).save_pretrained(path)
    DPTImageProcessor(size={"height": 56, "width": 56}, keep_aspect_ratio=True, ensure_multiple_of=14).save_pretrained(path)
    return path


def test_depth_model_source_loads_a_saved_model(tiny_depth_anything):
    from md3d.perception.sources.depth_model import DepthModelSource

    image = np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    pm = DepthModelSource(tiny_depth_anything, fov_deg=90.0)(image)
    assert pm.points.shape == (48, 64, 3) and pm.metric and pm.valid.any()
    assert pm.K[0, 0] == pytest.approx(32.0)  # (W/2) / tan(45 deg)
    pm2 = DepthModelSource(tiny_depth_anything, intrinsics=[50.0, 50.0, 31.5, 23.5])(image)
    assert pm2.K[0, 0] == 50.0
    np.testing.assert_allclose(pm2.points[..., 2], pm.points[..., 2])  # same depth, deterministic


def test_depth_model_missing_or_empty_dir(tmp_path):
    from md3d.perception.sources.depth_model import DepthModelSource

    image = np.zeros((8, 8, 3), np.uint8)
    with pytest.raises(CheckpointError, match="not found"):
        DepthModelSource(tmp_path / "none")(image)
    with pytest.raises(CheckpointError, match="cannot load"):
        DepthModelSource(tmp_path)(image)


@pytest.fixture(scope="module")
def tiny_sam(tmp_path_factory):
    from transformers import (
        SamConfig,
        SamImageProcessor,
        SamMaskDecoderConfig,
        SamModel,
        SamProcessor,
        SamPromptEncoderConfig,
        SamVisionConfig,
    )

    vision = SamVisionConfig(
        hidden_size=32, output_channels=16, num_hidden_layers=2, num_attention_heads=2, image_size=64, patch_size=8,
        mlp_dim=64, global_attn_indexes=[1], window_size=4, num_pos_feats=8,
    )
    prompt = SamPromptEncoderConfig(hidden_size=16, image_size=64, patch_size=8, mask_input_channels=4)
    decoder = SamMaskDecoderConfig(hidden_size=16, num_hidden_layers=2, num_attention_heads=2, mlp_dim=32,
                                   iou_head_hidden_dim=16)
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("sam")
    SamModel(SamConfig(vision_config=vision, prompt_encoder_config=prompt, mask_decoder_config=decoder)).save_pretrained(path)
    SamProcessor(SamImageProcessor(size={"longest_edge": 64}, pad_size={"height": 64, "width": 64})).save_pretrained(path)
    return path


def test_sam_segmenter_returns_an_image_sized_mask(tiny_sam):
    from md3d.perception.segmenters import SamSegmenter

    image = np.random.default_rng(1).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    seg = SamSegmenter(model_dir=tiny_sam)
    mask = seg(image, (30, 20))  # the seeded random model predicts a non-empty mask
    assert mask.shape == (48, 64) and mask.dtype == bool and mask.any()
    np.testing.assert_array_equal(seg(image, (30, 20)), mask)  # deterministic
    boxed = seg(image, (30, 20), box=(10, 5, 50, 40))
    assert boxed.shape == (48, 64)


def test_sam_missing_dir(tmp_path):
    from md3d.perception.segmenters import SamSegmenter

    with pytest.raises(CheckpointError, match="segmenter=sam: checkpoint directory .* not found"):
        SamSegmenter(model_dir=tmp_path / "x")(np.zeros((8, 8, 3), np.uint8), (1, 1))


def test_sam_segmenter_takes_the_prompts_as_point_labels(tiny_sam):
    from md3d.perception.segmenters import SamSegmenter
    from md3d.perception.segmenters.sam import sam_prompts

    assert sam_prompts((30, 20), [(5, 6, 0), (7, 8, 1)], (1, 2, 3, 4)) == {
        "input_points": [[[[30.0, 20.0], [5.0, 6.0], [7.0, 8.0]]]], "input_labels": [[[1, 0, 1]]],
        "input_boxes": [[[1.0, 2.0, 3.0, 4.0]]]}
    image = np.random.default_rng(1).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    seg = SamSegmenter(model_dir=tiny_sam)
    plain = seg(image, (30, 20))
    prompted = seg(image, (30, 20), points=[(5, 6, 0), (50, 40, 1)], box=(2, 2, 60, 45))
    assert prompted.shape == (48, 64) and prompted.dtype == bool
    assert not np.array_equal(prompted, plain)  # the prompts reach the model
    np.testing.assert_array_equal(seg(image, (30, 20), points=[(5, 6, 0), (50, 40, 1)], box=(2, 2, 60, 45)),
                                  prompted)


def test_perceive_with_segmenter_sam_passes_object_points(tiny_sam, box_scene):
    from md3d.perception import perceive

    from .conftest import depth_cfg

    image = np.random.default_rng(2).integers(0, 255, box_scene.image.shape, dtype=np.uint8)
    u, v = box_scene.object_px
    clicks = {"object": [u, v], "target": box_scene.target_px, "gripper_xyz": [0.1, -0.3, 0.9],
              "object_points": [[u + 3, v + 3, 1], [2, 2, 0]]}
    seg = {"_target_": "md3d.perception.segmenters.SamSegmenter", "model_dir": str(tiny_sam)}
    scene = perceive(image, depth_cfg(box_scene.depth.copy(), box_scene.K), clicks, segmenter_cfg=seg)
    assert scene.object_mask.shape == box_scene.depth.shape and scene.clicks.object_points[1] == (2.0, 2.0, 0)


def test_sam_classes_follow_the_checkpoint_model_type(tmp_path, tiny_sam):
    from transformers import Sam2Model, Sam2Processor, SamModel, SamProcessor

    from md3d.perception.segmenters.sam import sam_classes

    assert sam_classes(tiny_sam) == (SamProcessor, SamModel)
    (tmp_path / "config.json").write_text('{"model_type": "sam2"}')
    assert sam_classes(tmp_path) == (Sam2Processor, Sam2Model)
