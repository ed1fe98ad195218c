# Monocular metric depth from transformers' AutoModelForDepthEstimation (Depth Pro, Depth Anything metric, ...)
# loaded from a local directory (save_pretrained layout with the image processor).
_target_: md3d.perception.sources.DepthModelSource
model_dir: ???
device: cpu
intrinsics: null        # [fx, fy, cx, cy] / file; null = the model's focal estimate, else fov_deg
fov_deg: 60.0           # horizontal field of view assumed when neither is available
