"""Generated episodes in the curated-data schema: object names from instructions, meta keys."""

from md3d.data.episodes.schema import REQUIRED_META
from md3d.pipeline.episode_io import episode_meta, object_name


def test_object_name_from_instructions():
    assert object_name("put the red cube in the blue bowl") == "red cube"
    assert object_name("Pick up the carrot and put it on the plate") == "carrot"
    assert object_name("move a spoon to the left of the pot") == "spoon"
    assert object_name("wave hello") == "object"


def test_meta_has_every_required_key():
    meta = episode_meta("put the cup on the plate", 8, 4, 10, 0.05, 0.03, (64, 64), {"scene": "depth"})
    assert set(REQUIRED_META) <= set(meta)
    assert meta["object_name"] == "cup" and meta["source"] == "md3d_sample" and meta["image_size"] == [64, 64]
