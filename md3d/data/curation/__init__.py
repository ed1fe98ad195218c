"""Curation: the runner (`runner`, source -> stages -> shards), the source protocol (`sources`), the quality
filters' vocabulary (`filters`), BridgeData readers (`bridge`, `safe_pickle`) and the labelling stages
(`labelling`, built on perception)."""
