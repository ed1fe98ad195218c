# CoTracker (offline) for real videos, from a local checkpoint: a TorchScript export, or a state dict
# plus a local co-tracker checkout (repo_dir with hubconf.py).
_target_: md3d.eval.trackers.CoTrackerTracker
checkpoint: ???
repo_dir: null
entry: cotracker3_offline
device: cpu
