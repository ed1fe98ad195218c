"""The episode schema (`schema`) and WebDataset shards of episodes (`shards`): what every other part reads."""
