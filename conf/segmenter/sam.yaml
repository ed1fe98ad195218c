# Segment Anything through transformers (SamModel + SamProcessor) from a local directory, e.g. facebook/sam-vit-base.
_target_: md3d.perception.segmenters.SamSegmenter
model_dir: ???
device: cpu
multimask: true   # pick the best of SAM's three masks by predicted IoU
