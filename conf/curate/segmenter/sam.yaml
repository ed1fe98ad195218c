# SAM through transformers from a local directory (md3d.perception's segmenter), prompted by box + click.
_target_: md3d.perception.segmenters.SamSegmenter
model_dir: ???
