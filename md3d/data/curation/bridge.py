"""BridgeData readers: the raw folder layout, RLDS `bridge_dataset` TFRecords and the numpy `out.npy` format.

All three yield `BridgeEpisode`s (frames of one camera, proprioceptive state, commanded actions, the
instruction). Pickled inputs (obs_dict.pkl, policy_out.pkl, out.npy) are read with md3d's restricted
unpickler (`md3d.data.curation.safe_pickle`), which admits only numpy arrays and plain containers, never code.

Conventions shared by the readers: `state` is (T, 7) ``[x, y, z, roll, pitch, yaw, gripper]`` with one row
per frame; `action` is (A, 7) with ``action[t]`` commanded at frame t and ``action[:, 6]`` the gripper
command (1 open, 0 closed). RLDS steps carry an action per frame (A = T); raw and numpy trajectories have
none after their last frame (A = T - 1).

Raw depth (optional `depth_images<camera>/`): `im_<t>.png` 16-bit with metres = value / `depth_scale`
(default 1000, i.e. millimetres) or `im_<t>.npy` in metres, one per RGB frame.

Latency (raw layout only, the numpy and RLDS converters have already applied it): data collected before
2021-07-23 has a one-frame camera delay, so, exactly as Bridge's ``bridgedata_raw_to_numpy.py``, the first
frame and state are dropped and the last action is dropped. The collection date is read from the dated
folder above ``raw/`` (``%Y-%m-%d_%H-%M-%S``, as Bridge's script does); where that folder name is not a
date, from the first ``obs_dict['time_stamp']`` if it is a Unix time; otherwise no shift is applied and
``meta['collected']`` is None.
"""

from __future__ import annotations

import io
import json
import os
import re
from collections.abc import Callable, Iterator
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from md3d.data.curation import safe_pickle
from md3d.errors import DataError

BRIDGE_FPS = 5.0
LATENCY_CUTOFF = datetime(2021, 7, 23)
_DATED = "%Y-%m-%d_%H-%M-%S"

ArrayOrLoader = np.ndarray | Callable[[], np.ndarray]


class BridgeEpisode:
    """One Bridge trajectory from one camera; frames and depth may be decoded lazily on first access."""

    def __init__(
        self,
        id: str,
        source: str,
        instruction: str,
        state: np.ndarray | None,
        action: np.ndarray,
        frames: ArrayOrLoader,
        depth: ArrayOrLoader | None = None,
        K: np.ndarray | None = None,
        fps: float = BRIDGE_FPS,
        meta: dict[str, Any] | None = None,
        num_steps: int | None = None,
    ) -> None:
        self.id = str(id)
        self.source = source
        self.instruction = instruction.strip()
        self.state = None if state is None else np.asarray(state, dtype=np.float32)
        self.action = np.asarray(action, dtype=np.float32).reshape(-1, 7)
        self.K = None if K is None else np.asarray(K, dtype=np.float64)
        self.fps = float(fps)
        self.meta = dict(meta or {})
        self._frames = frames
        self._depth = depth
        if num_steps is None:
            num_steps = len(self.state) if self.state is not None else len(self.frames)
        self.num_steps = int(num_steps)
        if self.state is not None and self.state.shape != (self.num_steps, 7):
            raise DataError(f"{self.id}: state must be ({self.num_steps}, 7), got {self.state.shape}")
        if len(self.action) not in (self.num_steps, self.num_steps - 1):
            raise DataError(f"{self.id}: {len(self.action)} actions for {self.num_steps} frames")

    @property
    def frames(self) -> np.ndarray:
        """(T, H, W, 3) uint8 RGB frames of the chosen camera (decoded on first access)."""
        if callable(self._frames):
            self._frames = self._frames()
        f = self._frames
        if f.ndim != 4 or f.shape[-1] != 3 or f.dtype != np.uint8:
            raise DataError(f"{self.id}: frames must be uint8 (T, H, W, 3), got {f.dtype} {f.shape}")
        if hasattr(self, "num_steps") and len(f) != self.num_steps:
            raise DataError(f"{self.id}: {len(f)} frames for {self.num_steps} steps")
        return f

    @property
    def depth(self) -> np.ndarray | None:
        """(T, H, W) float32 depth in metres where the recording has it, else None."""
        if callable(self._depth):
            self._depth = np.asarray(self._depth(), dtype=np.float32)
        return self._depth

    @property
    def has_depth(self) -> bool:
        """Whether depth images exist for this episode (without decoding them)."""
        return self._depth is not None

    @property
    def gripper_command(self) -> np.ndarray:
        """(A,) commanded gripper opening, 1 open and 0 closed."""
        return self.action[:, 6]

    def __repr__(self) -> str:
        return f"BridgeEpisode(id={self.id!r}, source={self.source!r}, steps={self.num_steps}, instruction={self.instruction!r})"


def decode_image(data: bytes) -> np.ndarray:
    """Decode JPEG/PNG bytes to uint8 (H, W, 3) RGB."""
    from PIL import Image

    with Image.open(io.BytesIO(bytes(data))) as im:
        return np.asarray(im.convert("RGB"), dtype=np.uint8).copy()


def _stack_frames(frames: list[np.ndarray], what: str) -> np.ndarray:
    """Stack per-frame images, with one clear error if their sizes differ."""
    if not frames:
        raise DataError(f"{what}: no frames")
    shapes = {f.shape for f in frames}
    if len(shapes) != 1:
        raise DataError(f"{what}: frames of different sizes {sorted(shapes)}")
    return np.stack(frames).astype(np.uint8)


# --------------------------------------------------------------------------------------------- raw layout


def find_raw_trajectories(root: str | os.PathLike) -> list[Path]:
    """All trajectory folders ``.../raw/traj_group*/traj*`` under `root` (or `root` itself), sorted."""
    root = Path(root)
    if not root.exists():
        raise DataError(f"bridge_raw: no such folder {root}")
    if (root / "obs_dict.pkl").is_file():
        return [root]
    found = [p for p in root.glob("**/raw/traj_group*/traj*") if p.is_dir() and (p / "obs_dict.pkl").is_file()]
    return sorted(found, key=lambda p: _natural_key(str(p.relative_to(root))))


def _natural_key(text: str) -> list[Any]:
    """Sort key that orders traj2 before traj10."""
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", text)]


def collection_date(traj_dir: Path, time_stamp: Any = None) -> datetime | None:
    """When a raw trajectory was collected: from the dated folder above raw/, else a Unix time stamp."""
    parts = traj_dir.parts
    raw_at = [i for i, q in enumerate(parts) if q == "raw"]
    if raw_at and raw_at[-1] > 0:
        try:
            return datetime.strptime(parts[raw_at[-1] - 1], _DATED)
        except ValueError:
            pass
    if time_stamp is not None:
        ts = np.asarray(time_stamp, dtype=np.float64).ravel()
        if ts.size and ts[0] > 1e9:  # seconds since 1970, i.e. after 2001
            return datetime.fromtimestamp(float(ts[0]), tz=timezone.utc).replace(tzinfo=None)
    return None


def _raw_id(traj_dir: Path, root: Path) -> str:
    """Episode id from the trajectory's path below the root, without the 'raw' level."""
    rel = traj_dir.relative_to(root) if traj_dir != root and root in traj_dir.parents else Path(*traj_dir.parts[-4:])
    return "_".join(p for p in rel.parts if p != "raw")


def _read_lang(traj_dir: Path) -> str:
    """First instruction line of lang.txt (Bridge appends 'confidence: x' lines), or ''."""
    p = traj_dir / "lang.txt"
    if not p.is_file():
        return ""
    for line in p.read_text(encoding="utf-8", errors="replace").splitlines():
        if line.strip() and "confidence" not in line:
            return line.strip()
    return ""


def _raw_actions(traj_dir: Path) -> np.ndarray:
    """Actions from policy_out.pkl: a list of dicts with 'actions' (Bridge) or a list/array of vectors."""
    acts = safe_pickle.load(traj_dir / "policy_out.pkl")
    if isinstance(acts, (list, tuple)) and acts and isinstance(acts[0], dict):
        try:
            acts = [a["actions"] for a in acts]
        except KeyError:
            raise DataError(f"{traj_dir / 'policy_out.pkl'}: dict entries without 'actions'") from None
    arr = np.asarray(acts, dtype=np.float32)
    if arr.ndim != 2 or arr.shape[1] != 7:
        raise DataError(f"{traj_dir / 'policy_out.pkl'}: expected (N-1, 7) actions, got {arr.shape}")
    return arr


def _image_files(folder: Path, pattern: str) -> list[Path]:
    """Files im_<t>.<ext> in `folder`, ordered by t."""
    files = [p for p in folder.glob(pattern) if re.fullmatch(r"im_\d+\.\w+", p.name)]
    return sorted(files, key=lambda p: int(p.stem.split("_")[1]))


def _load_depth_files(files: list[Path], depth_scale: float) -> np.ndarray:
    """Depth frames from .npy (metres) or 16-bit PNG (value / depth_scale metres)."""
    from PIL import Image

    out = []
    for p in files:
        if p.suffix == ".npy":
            out.append(np.load(p, allow_pickle=False).astype(np.float32))
        else:
            with Image.open(p) as im:
                out.append(np.asarray(im, dtype=np.float32) / float(depth_scale))
    return np.stack(out)


def read_raw_trajectory(
    traj_dir: str | os.PathLike, root: str | os.PathLike | None = None, camera: int = 0, depth_scale: float = 1000.0
) -> BridgeEpisode:
    """Read one raw-layout trajectory folder (images<camera>/, obs_dict.pkl, policy_out.pkl, lang.txt)."""
    traj_dir = Path(traj_dir)
    root = Path(root) if root is not None else traj_dir
    obs = safe_pickle.load(traj_dir / "obs_dict.pkl")
    if not isinstance(obs, dict) or "full_state" not in obs:
        raise DataError(f"{traj_dir / 'obs_dict.pkl'}: expected a dict with 'full_state'")
    state = np.asarray(obs["full_state"], dtype=np.float32)
    actions = _raw_actions(traj_dir)
    images = _image_files(traj_dir / f"images{camera}", "im_*.jpg")
    if not images:
        raise DataError(f"{traj_dir}: no images{camera}/im_<t>.jpg files")
    n = len(images)
    if state.shape != (n, 7) or len(actions) != n - 1:
        raise DataError(
            f"{traj_dir}: {n} images need full_state ({n}, 7) and {n - 1} actions, "
            f"got {state.shape} and {len(actions)}"
        )
    depth_files = _image_files(traj_dir / f"depth_images{camera}", "im_*")
    if depth_files and len(depth_files) != n:
        raise DataError(f"{traj_dir}: {len(depth_files)} depth images for {n} frames")
    date = collection_date(traj_dir, obs.get("time_stamp"))
    shift = date is not None and date < LATENCY_CUTOFF
    first = 1 if shift else 0
    if shift:
        state, actions = state[1:], actions[:-1]
    image_files = images[first:]
    depth_sel = depth_files[first:] if depth_files else None

    def load_frames() -> np.ndarray:
        from md3d.io import read_image

        return _stack_frames([read_image(p) for p in image_files], str(traj_dir))

    meta = {
        "path": str(traj_dir),
        "collected": None if date is None else date.isoformat(),
        "latency_shift": bool(shift),
        "camera": camera,
    }
    if "eef_transform" in obs:
        meta["has_eef_transform"] = True
    return BridgeEpisode(
        id=_raw_id(traj_dir, root),
        source="bridge_raw",
        instruction=_read_lang(traj_dir),
        state=state,
        action=actions,
        frames=load_frames,
        depth=(lambda: _load_depth_files(depth_sel, depth_scale)) if depth_sel else None,
        meta=meta,
    )


def read_raw(
    root: str | os.PathLike, camera: int = 0, depth_scale: float = 1000.0, trajectories: list[Path] | None = None
) -> Iterator[BridgeEpisode]:
    """Yield every raw-layout trajectory under `root` (frames are decoded on first access)."""
    root = Path(root)
    for traj in trajectories if trajectories is not None else find_raw_trajectories(root):
        yield read_raw_trajectory(traj, root=root, camera=camera, depth_scale=depth_scale)


# ------------------------------------------------------------------------------------------- RLDS records


def load_feature_spec(features_json: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """Flatten a TFDS features.json into {'steps/observation/state': {kind, shape, dtype, in_steps}, ...}."""
    p = Path(features_json)
    try:
        tree = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise DataError(f"{p}: cannot read the TFDS feature description ({exc})") from exc
    out: dict[str, dict[str, Any]] = {}

    def walk(node: dict[str, Any], prefix: str, in_steps: bool) -> None:
        if "featuresDict" in node:
            for name, child in node["featuresDict"]["features"].items():
                walk(child, f"{prefix}/{name}" if prefix else name, in_steps)
        elif "sequence" in node:
            walk(node["sequence"]["feature"], prefix, True)
        elif "image" in node:
            img = node["image"]
            out[prefix] = {"kind": "image", "shape": _dims(img), "dtype": img.get("dtype"),
                           "encoding": img.get("encodingFormat"), "in_steps": in_steps}
        elif "text" in node:
            out[prefix] = {"kind": "text", "shape": (), "dtype": "string", "in_steps": in_steps}
        elif "tensor" in node:
            t = node["tensor"]
            out[prefix] = {"kind": "tensor", "shape": _dims(t), "dtype": t.get("dtype", "float32"),
                           "in_steps": in_steps}

    walk(tree, "", False)
    return out


def _dims(node: dict[str, Any]) -> tuple[int, ...]:
    """Shape tuple of a TFDS tensor/image node."""
    return tuple(int(d) for d in node.get("shape", {}).get("dimensions", []))


_DEFAULT_SPEC: dict[str, dict[str, Any]] = {
    "steps/observation/state": {"kind": "tensor", "shape": (7,), "dtype": "float32", "in_steps": True},
    "steps/action": {"kind": "tensor", "shape": (7,), "dtype": "float32", "in_steps": True},
    "steps/language_instruction": {"kind": "text", "shape": (), "dtype": "string", "in_steps": True},
    "steps/is_first": {"kind": "tensor", "shape": (), "dtype": "bool", "in_steps": True},
    "steps/is_last": {"kind": "tensor", "shape": (), "dtype": "bool", "in_steps": True},
    "episode_metadata/file_path": {"kind": "text", "shape": (), "dtype": "string", "in_steps": False},
    "episode_metadata/episode_id": {"kind": "tensor", "shape": (), "dtype": "int32", "in_steps": False},
    **{f"steps/observation/image_{i}": {"kind": "image", "shape": (), "dtype": "uint8", "in_steps": True}
       for i in range(4)},
}


def decode_example(record: bytes, spec: dict[str, dict[str, Any]], keys: set[str] | None = None) -> dict[str, Any]:
    """Parse one serialized tf.train.Example into numpy arrays / lists of bytes / strings per `spec`.

    Tensors become arrays of shape (T, *shape) for step features and `shape` otherwise; images stay
    encoded (a list of bytes, one per step) so that they are decoded only when needed; text becomes str
    (a list of str for step features).
    """
    from tfrecord import example_pb2

    ex = example_pb2.Example()
    try:
        ex.ParseFromString(bytes(record))
    except Exception as exc:  # protobuf's DecodeError
        raise DataError(f"not a tf.train.Example ({exc})") from exc
    fmap = ex.features.feature
    out: dict[str, Any] = {}
    for key, s in spec.items():
        if key not in fmap or (keys is not None and key not in keys):
            continue
        feat = fmap[key]
        kind = feat.WhichOneof("kind")
        values = getattr(feat, kind).value if kind else []
        if s["kind"] == "image":
            out[key] = list(values)
        elif s["kind"] == "text":
            texts = [v.decode("utf-8", errors="replace") for v in values]
            out[key] = texts if s["in_steps"] else (texts[0] if texts else "")
        else:
            dtype = np.dtype("bool" if s["dtype"] == "bool" else s["dtype"])
            arr = np.array(values, dtype=np.float32 if kind == "float_list" else np.int64).astype(dtype, copy=False)
            shape = tuple(s["shape"])
            out[key] = arr.reshape((-1, *shape)) if s["in_steps"] else arr.reshape(shape or ())
    return out


def find_rlds_files(path: str | os.PathLike, split: str = "train") -> list[Path]:
    """TFRecord shards of `split` in a TFDS folder (or the file itself)."""
    p = Path(path)
    if p.is_file():
        return [p]
    if not p.is_dir():
        raise DataError(f"bridge_rlds: no such file or folder {p}")
    files = sorted(p.glob(f"*-{split}.tfrecord-*")) or sorted(p.glob("*.tfrecord*"))
    files = [f for f in files if not f.name.endswith(".index")]
    if not files:
        raise DataError(f"bridge_rlds: no *-{split}.tfrecord-* files in {p}")
    return files


def _rlds_id(file_path: str, episode_id: int, fallback: str) -> str:
    """Stable id from the original file path (below bridge_data_v*) and the episode index in it."""
    parts = [q for q in Path(file_path).parent.parts if q not in ("/", "")] if file_path else []
    starts = [i for i, q in enumerate(parts) if q.startswith("bridge_data")]
    keep = parts[starts[-1] + 1:] if starts else parts[-3:]
    return "_".join([*keep, str(episode_id)]) if keep else fallback


def read_rlds(path: str | os.PathLike, split: str = "train", camera: int = 0) -> Iterator[BridgeEpisode]:
    """Yield the episodes of RLDS `bridge_dataset` TFRecords (no TensorFlow: the `tfrecord` package)."""
    from tfrecord.reader import tfrecord_iterator

    files = find_rlds_files(path, split)
    folder = files[0].parent
    spec = load_feature_spec(folder / "features.json") if (folder / "features.json").is_file() else _DEFAULT_SPEC
    image_key = f"steps/observation/image_{camera}"
    if image_key not in spec:
        raise DataError(f"bridge_rlds: no camera {camera} ({image_key}) in {folder / 'features.json'}")
    keys = {"steps/observation/state", "steps/action", "steps/language_instruction", "steps/is_first",
            "episode_metadata/file_path", "episode_metadata/episode_id", image_key}
    seen: set[str] = set()
    for file in files:
        for index, record in enumerate(tfrecord_iterator(str(file))):
            try:
                ex = decode_example(record, spec, keys)
            except DataError as exc:
                raise DataError(f"{file} record {index}: {exc}") from None
            yield _rlds_episode(ex, file, index, image_key, seen)


def _rlds_episode(ex: dict[str, Any], file: Path, index: int, image_key: str, seen: set[str]) -> BridgeEpisode:
    """Build a BridgeEpisode from one decoded RLDS example."""
    where = f"{file.name} record {index}"
    for key in ("steps/observation/state", "steps/action", image_key):
        if key not in ex:
            raise DataError(f"{where}: missing feature {key}")
    state, action, encoded = ex["steps/observation/state"], ex["steps/action"], ex[image_key]
    if len(encoded) != len(state):
        raise DataError(f"{where}: {len(encoded)} images for {len(state)} steps")
    lang = next((s for s in ex.get("steps/language_instruction", []) if s.strip()), "")
    file_path = ex.get("episode_metadata/file_path", "")
    episode_id = int(ex.get("episode_metadata/episode_id", index))
    eid = _rlds_id(file_path, episode_id, fallback=f"{file.stem}_{index}")
    if eid in seen:
        eid = f"{eid}_r{index}"
    seen.add(eid)
    meta = {"file_path": file_path, "episode_id": episode_id, "record": f"{file.name}:{index}", "camera": image_key}
    if "steps/is_first" in ex:
        meta["is_first_ok"] = bool(ex["steps/is_first"][0])
    return BridgeEpisode(
        id=eid,
        source="bridge_rlds",
        instruction=lang,
        state=state,
        action=action,
        frames=lambda: _stack_frames([decode_image(b) for b in encoded], where),
        meta=meta,
    )


# ------------------------------------------------------------------------------------------ numpy format


def find_numpy_files(path: str | os.PathLike) -> list[Path]:
    """`out.npy` files under `path` (or the file itself), sorted."""
    p = Path(path)
    if p.is_file():
        return [p]
    if not p.is_dir():
        raise DataError(f"bridge_numpy: no such file or folder {p}")
    files = sorted(p.glob("**/out.npy"), key=lambda q: _natural_key(str(q)))
    if not files:
        raise DataError(f"bridge_numpy: no out.npy files under {p}")
    return files


def read_numpy(path: str | os.PathLike, camera: int = 0) -> Iterator[BridgeEpisode]:
    """Yield trajectories of Bridge's numpy format (`out.npy`: a list of trajectory dicts)."""
    root = Path(path)
    for file in find_numpy_files(root):
        trajs = safe_pickle.load_npy(file)
        base = file.parent.relative_to(root) if root.is_dir() else Path(file.parent.name)
        prefix = "_".join(base.parts) or file.parent.name
        for i, traj in enumerate(np.asarray(trajs, dtype=object).ravel()):
            yield _numpy_episode(traj, f"{prefix}_{i}", f"{file}[{i}]", camera)


def _numpy_episode(traj: Any, eid: str, where: str, camera: int) -> BridgeEpisode:
    """Build a BridgeEpisode from one trajectory dict of the numpy format."""
    try:
        obs, nxt, acts = traj["observations"], traj["next_observations"], traj["actions"]
    except (KeyError, TypeError, IndexError):
        raise DataError(f"{where}: expected a dict with observations, next_observations, actions") from None
    key = f"images{camera}"
    if not obs or key not in obs[0]:
        raise DataError(f"{where}: observations have no {key}")
    # Observation t and next observation T-1 together are the T frames of the trajectory.
    steps = [*obs, nxt[-1]] if nxt else list(obs)
    state = np.stack([np.asarray(o["state"], dtype=np.float32) for o in steps]) if "state" in obs[0] else None
    lang = traj.get("language") or [""]
    lang = lang[0] if isinstance(lang, (list, tuple, np.ndarray)) else str(lang)
    return BridgeEpisode(
        id=eid,
        source="bridge_numpy",
        instruction=str(lang or ""),
        state=state,
        action=np.asarray(acts, dtype=np.float32),
        frames=lambda: _stack_frames([np.asarray(o[key], dtype=np.uint8) for o in steps], where),
        meta={"path": where, "camera": camera},
        num_steps=len(steps),
    )


READERS: dict[str, Callable[..., Iterator[BridgeEpisode]]] = {
    "bridge_raw": read_raw,
    "bridge_rlds": read_rlds,
    "bridge_numpy": read_numpy,
}
