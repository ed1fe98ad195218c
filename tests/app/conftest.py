"""The app tests reuse the pipeline tests' user scene (the demo scene saved as image.png + depth.npy)."""

from ..pipeline.conftest import user_scene  # noqa: F401 - a fixture, used by name
