# Curated Bridge shards (python curate.py source=bridge_rlds ...) as training batches.
_target_: md3d.data.loading.datamodule.EpisodeDataModule
train_shards: ${oc.env:MD3D_DATA,data}/bridge   # folder (split below), glob, brace pattern or list
val_shards: ${.train_shards}
train_split: train
val_split: val
image_size: ["${backbone.height}", "${backbone.width}"]   # the backbone's resolution (height, width): frames
                                                         #   are resized + centre-cropped, K follows
num_frames: ${backbone.num_frames}                       # the backbone's clip length
stride: 1                  # Bridge is 5 Hz; stride 2 halves the frame rate for longer motions
start_jitter: 4
batch_size: 1
val_batch_size: null
num_workers: 4
persistent_workers: true
pin_memory: true
shuffle_buffer: 256
resampled: auto
epoch_size: null
seed: ${oc.select:seed,0}
latents_backbone: null
generate: null
allow_partial: false       # read a shard folder whose manifest is missing or disagrees with its shards (opt-in)
max_skips: 1000            # stop (one line) after this many unreadable samples/shards in a row
