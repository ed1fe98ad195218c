"""md3d's data, one package per job: `episodes` (the episode schema and its shards), `synthetic` (the
procedural tabletop world), `loading` (the Lightning DataModule and its clips) and `curation` (the curation
runner, its sources and quality filters, the Bridge readers and the labelling stages)."""
