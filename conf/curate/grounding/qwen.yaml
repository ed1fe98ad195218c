# Qwen-VL (Qwen2.5-VL: coords=absolute; Qwen2-VL: coords=relative1000) from a local directory.
_target_: md3d.data.labelling.grounding.QwenGrounder
model_dir: ???
device: cpu
max_new_tokens: 128
coords: absolute
max_distance: 0.15
