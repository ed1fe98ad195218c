# BridgeData's raw layout: .../<date>/raw/traj_group*/traj*/{images0/im_<t>.jpg, obs_dict.pkl, policy_out.pkl,
# lang.txt, depth_images0/}. Pickles are read with md3d's restricted unpickler (numpy arrays and containers only).
defaults:
  - /curate/labeller@labeller: bridge
  - _self_
_target_: md3d.data.curation.labelling.source.BridgeSource
_recursive_: false   # the labeller is built on first use, so dry runs load no model
reader: raw
path: ???
camera: 0           # images<camera>/
depth_scale: 1000.0 # depth_images PNG value / depth_scale = metres
limit: null
