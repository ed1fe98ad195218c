"""The curation source protocol: anything that yields Episodes in slices and describes itself."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any, Protocol, runtime_checkable

from md3d.data.episodes.schema import Episode


@runtime_checkable
class EpisodeSource(Protocol):
    """A source of episodes for `md3d.data.curation.runner` (synthetic world, Bridge RLDS/raw/numpy readers, ...).

    `iter_episodes(slice_index, num_slices)` yields, in a deterministic order, the episodes of one of
    `num_slices` disjoint slices (slice k holds episodes k, k + num_slices, ... of the full order), so
    parallel workers or separate jobs can each take a slice and the union is the whole source.
    `describe()` returns JSON-serialisable settings: recorded in the manifest and printed by dry runs;
    include `num_episodes` when it is known (progress bars use it).
    Sources are instantiated by Hydra from `conf/source/<name>.yaml` and must be picklable (parallel
    curation sends them to worker processes).
    """

    def iter_episodes(self, slice_index: int = 0, num_slices: int = 1) -> Iterator[Episode]:
        """Yield the episodes of slice `slice_index` of `num_slices`."""
        ...

    def describe(self) -> dict[str, Any]:
        """Settings and size of the source, JSON-serialisable."""
        ...
