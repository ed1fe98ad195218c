"""The synthetic tabletop world: scenes (`scene_gen`), their ray-cast frames (`render`) and exactly labelled
episodes, the demo scene and the curation source built from them (`world`)."""
