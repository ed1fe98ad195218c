# Qwen-VL from a local directory (coords: auto = by model type; Qwen2-VL relative1000, Qwen2.5-VL absolute).
_target_: md3d.data.curation.labelling.grounding.QwenGrounder
model_dir: ???
device: cpu
max_new_tokens: 128
coords: auto
max_distance: 0.15
