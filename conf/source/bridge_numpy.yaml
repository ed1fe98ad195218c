# BridgeData's numpy format: out.npy files (lists of trajectory dicts) from bridgedata_raw_to_numpy.py,
# unpickled with md3d's restricted unpickler.
defaults:
  - /curate/labeller@labeller: bridge
  - _self_
_target_: md3d.data.curation.labelling.source.BridgeSource
_recursive_: false   # the labeller is built on first use, so dry runs load no model
reader: numpy
path: ???
camera: 0
limit: null
