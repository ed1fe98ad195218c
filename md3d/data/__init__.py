"""Episodes, shards, the synthetic world, Bridge readers, curation and the Lightning DataModule."""
