"""Training batches: the Lightning DataModule (`datamodule`) over clips cut from shards (`clips`)."""
