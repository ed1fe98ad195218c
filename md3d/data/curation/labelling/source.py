"""Bridge as a curation source (`conf/source/bridge_{rlds,raw,numpy}.yaml`): readers + the labeller stage.

Implements md3d.data.curation.sources.EpisodeSource. Its items are `BridgeEpisode`s; `stages()` hands the runner the
labeller that turns each into a schema Episode (or rejects it with a counted reason), so labelling runs in
whichever worker process read the episode. `preview()` lists episodes without running any model (dry runs).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from md3d.data.curation import bridge
from md3d.data.curation.labelling.events import grasp_release
from md3d.errors import InputError
from md3d.utils.plain import to_plain
from md3d.utils.typed import require_one_of

READERS = ("rlds", "raw", "numpy", "synthetic")


class BridgeSource:
    """Episodes of one Bridge format (`reader`: rlds, raw, numpy; or synthetic for weight-free checks)."""

    def __init__(self, reader: str, path: str | None = None, labeller: Any = None, camera: int = 0,
                 split: str = "train", depth_scale: float = 1000.0, limit: int | None = None,
                 num_episodes: int = 8, seed: int = 0, world: dict | None = None) -> None:
        require_one_of("source.reader", reader, READERS)
        if reader != "synthetic" and path in (None, "", "???"):
            raise InputError(f"source.path: give the Bridge {reader} data location, e.g. source.path=/data/bridge")
        self.reader = reader
        self.name = f"bridge_{reader}"
        self.path = None if path is None else str(path)
        self._labeller_cfg = to_plain(labeller)
        self._labeller = None if isinstance(self._labeller_cfg, dict) else labeller
        self.camera = int(camera)
        self.split = split
        self.depth_scale = float(depth_scale)
        self.limit = None if limit is None else int(limit)
        self.num_episodes, self.seed = int(num_episodes), int(seed)
        self.world = None if world is None else dict(to_plain(world))

    def _all(self) -> Iterator[bridge.BridgeEpisode]:
        """Every episode of the source in its deterministic order (frames still encoded)."""
        if self.reader == "rlds":
            return bridge.read_rlds(self.path, split=self.split, camera=self.camera)
        if self.reader == "raw":
            return bridge.read_raw(self.path, camera=self.camera, depth_scale=self.depth_scale)
        if self.reader == "numpy":
            return bridge.read_numpy(self.path, camera=self.camera)
        from md3d.data.curation.labelling.synthetic import iter_synthetic_bridge

        return iter_synthetic_bridge(self.num_episodes, self.seed, self.world)

    def iter_bridge(self, slice_index: int = 0, num_slices: int = 1) -> Iterator[bridge.BridgeEpisode]:
        """BridgeEpisodes i = slice_index, slice_index + num_slices, ... (of the first `limit`)."""
        if not 0 <= slice_index < num_slices:
            raise InputError(f"slice: expected 0 <= slice < num_slices={num_slices}, got {slice_index}")
        if self.reader == "raw":  # list folders first, so a slice unpickles only its own trajectories
            trajs = bridge.find_raw_trajectories(self.path)[: self.limit]
            yield from bridge.read_raw(self.path, self.camera, self.depth_scale, trajs[slice_index::num_slices])
            return
        if self.reader == "synthetic":
            from md3d.data.curation.labelling.synthetic import iter_synthetic_bridge

            n = min(self.num_episodes, self.limit or self.num_episodes)
            yield from iter_synthetic_bridge(n, self.seed, self.world, range(slice_index, n, num_slices))
            return
        for i, ep in enumerate(self._all()):
            if self.limit is not None and i >= self.limit:
                return
            if i % num_slices == slice_index:
                yield ep

    def iter_episodes(self, slice_index: int = 0, num_slices: int = 1) -> Iterator[bridge.BridgeEpisode]:
        """The slice's items for the runner; `stages()` labels them into Episodes."""
        return self.iter_bridge(slice_index, num_slices)

    @property
    def labeller(self) -> Any:
        """The labeller, built from its config on first use (so dry runs never load a model)."""
        if self._labeller is None:
            cfg = self._labeller_cfg
            if cfg is None:
                raise InputError(f"source={self.name}: no labeller configured (source.labeller)")
            _check_given(cfg, "curate")
            from hydra.utils import instantiate

            self._labeller = instantiate(cfg)
        return self._labeller

    def stages(self) -> list[Callable[[Any], Any]]:
        """The labelling stage this source's items need (BridgeEpisode -> Episode, or Rejected)."""
        return [self.labeller.label]

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        if self._labeller_cfg is not None:
            state["_labeller"] = None  # workers build their own (models are not pickled)
        return state

    def preview(self, slice_index: int = 0, num_slices: int = 1) -> Iterator[dict[str, Any]]:
        """One dict per episode (id, steps, instruction, grasp, release) without decoding frames or models."""
        for ep in self.iter_bridge(slice_index, num_slices):
            grasp, release = grasp_release(ep.gripper_command)
            yield {"id": ep.id, "steps": ep.num_steps, "instruction": ep.instruction, "grasp": grasp,
                   "release": release, "depth": ep.has_depth}

    def describe(self) -> dict[str, Any]:
        """Settings recorded in the manifest; num_episodes where it is cheap to know."""
        info: dict[str, Any] = {"source": self.name, "reader": self.reader, "camera": self.camera}
        if self.reader == "synthetic":
            info.update(num_episodes=min(self.num_episodes, self.limit or self.num_episodes), seed=self.seed,
                        world=self.world)
        else:
            info["path"] = str(Path(self.path).resolve())
            if self.reader == "raw":
                info["num_episodes"] = len(bridge.find_raw_trajectories(self.path)[: self.limit])
            elif self.reader == "rlds":
                info["split"] = self.split
        if isinstance(self._labeller_cfg, dict):
            info["labeller"] = {k: v.get("_target_") if isinstance(v, dict) else v
                                for k, v in self._labeller_cfg.items() if k in ("pointmap", "gripper", "grounding", "segmenter")}
        return info


def _check_given(cfg: Any, prefix: str) -> None:
    """InputError naming the first '???' (mandatory, not given) value in a labeller config."""
    if isinstance(cfg, dict):
        for k, v in cfg.items():
            if v == "???":
                raise InputError(f"{prefix}.{k}: missing; set it on the command line ({prefix}.{k}=...)")
            _check_given(v, f"{prefix}.{k}")
