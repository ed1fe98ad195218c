# VGGT (the paper's choice; up to scale). pip install git+https://github.com/facebookresearch/vggt and put
# the weights (e.g. facebook/VGGT-1B: config.json + model.safetensors, or model.pt) in `checkpoint`.
_target_: md3d.perception.sources.VGGTSource
checkpoint: ???
device: cpu
resolution: 518         # model input size (longest side; the other side a multiple of 14)
conf_percentile: 20.0   # drop the least confident pixels (percent)
min_confidence: 1.0     # and those below this depth-head confidence
