# SAM through transformers from a local directory (md3d.perception's segmenter), prompted by box + click.
_target_: md3d.perception.segmenters.SamSegmenter
model_dir: ???     # SamModel + SamProcessor saved with save_pretrained (e.g. facebook/sam-vit-base)
device: cpu
multimask: true    # best of three masks by predicted IoU
