# Synthetic shards as training batches (md3d.data.loading.datamodule.EpisodeDataModule).
# The folder is generated on first use (prepare_data) when missing, from `generate`.
_target_: md3d.data.loading.datamodule.EpisodeDataModule
train_shards: ${oc.env:MD3D_DATA,data}/synthetic_small   # folder (split below), glob, brace pattern or list
val_shards: ${.train_shards}
train_split: train
val_split: val
image_size: ["${backbone.height}", "${backbone.width}"]   # the backbone's resolution (height, width): frames
                                                         #   are resized + centre-cropped, K follows
num_frames: ${backbone.num_frames}                       # the backbone's clip length
stride: 1
start_jitter: 0            # training clips may start up to this many frames late (never after the grasp)
batch_size: 2
val_batch_size: null       # null = batch_size
num_workers: 2
persistent_workers: true
pin_memory: false
shuffle_buffer: 64         # samples in the shuffle buffer per worker
resampled: auto            # auto = resampled shards under DDP (every rank gets data), plain otherwise
epoch_size: null           # samples per epoch when resampled; null = the manifest's train count
seed: ${oc.select:seed,0}
latents_backbone: null     # e.g. svd_tiny: also load latents.<name>.npy into batch["latents"]
generate:                  # md3d.data.synthetic.world.ensure_synthetic_shards arguments (null: never generate)
  num_episodes: 64
  seed: 0
  resolution: 64
  num_frames: 14
allow_partial: false       # read a shard folder whose manifest is missing or disagrees with its shards (opt-in)
max_skips: 1000            # stop (one line) after this many unreadable samples/shards in a row
