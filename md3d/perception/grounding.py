"""The object and the target found from the instruction when they were not clicked.

    grounding=words   weight-free: the instruction's colour and shape words ("the red cube", "the blue bowl",
                      "the banana") matched to the objects of the segmenter's label map (md3d.perception)
    grounding=qwen    boxes from a vision-language model passed in as `box_finder` (the pipeline passes the
                      curation's Qwen-VL stage, md3d.data.curation.labelling.grounding, from grounding_model=DIR)
    grounding=none    clicks only

The instruction is split at its placing preposition ("put the red cube | in | the blue bowl"): the words
before name the object, the words after the target. Each found part becomes the click at its interior
point, so the rest of perception runs exactly as with clicks. Without a gripper click or position the
gripper starts `GRIPPER_LIFT` above the object (said in the notes).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from md3d.errors import InputError
from md3d.utils.typed import require_one_of

GROUNDINGS = ("words", "qwen", "none")
GRIPPER_LIFT = 0.15  # metres (scene units up to scale) above the object where an unseen gripper starts
PLACING = (" on top of ", " onto ", " into ", " inside ", " next to ", " beside ", " in ", " on ", " near ",
           " to ", " at ")
COLOURS = ("red", "orange", "yellow", "green", "blue", "purple", "pink", "brown", "white", "black", "grey")
SYNONYMS = {"gray": "grey", "violet": "purple", "magenta": "pink", "cyan": "blue", "teal": "green", "wooden": "brown",
            "wood": "brown"}
FLAT = ("plate", "bowl", "dish", "tray", "pan", "lid", "saucer", "mat", "board", "towel", "cloth", "napkin")
LONG = ("banana", "carrot", "cucumber", "pen", "marker", "spoon", "fork", "knife", "spatula", "stick", "brush")
UPRIGHT = ("cube", "box", "block", "can", "cup", "mug", "bottle", "jar", "glass", "tin", "carton", "pot")
# Nouns that say a colour (what they usually are): "the banana" finds the yellow object.
NOUN_COLOURS = {"banana": "yellow", "lemon": "yellow", "corn": "yellow", "carrot": "orange", "orange": "orange",
                "tomato": "red", "apple": "red", "strawberry": "red", "pepper": "red", "lime": "green",
                "cucumber": "green", "broccoli": "green", "lettuce": "green", "eggplant": "purple", "grape": "purple"}


def _hint(grounding: str) -> str:
    return ("click it (object=[u,v] target=[u,v]), or let the instruction find it: grounding=words matches colour "
            "and shape words (\"the red cube\", \"the blue bowl\") to the segmented objects, grounding=qwen "
            "grounding_model=DIR uses local Qwen-VL weights" + (f" (grounding={grounding} found nothing)"
                                                                 if grounding != "none" else ""))


def missing_parts(clicks: dict[str, Any]) -> list[str]:
    """Which of object / target have no click."""
    return [k for k in ("object", "target") if clicks.get(k) is None]


def check_grounding(grounding: str) -> str:
    """The grounding setting, validated."""
    g = str(grounding or "none")
    require_one_of("grounding", g, GROUNDINGS)
    return g


def require_clicks(clicks: dict[str, Any], grounding: str) -> None:
    """InputError naming both ways when object or target has neither a click nor a grounding to find it."""
    missing = missing_parts(clicks)
    if missing and check_grounding(grounding) == "none":
        raise InputError(f"{missing[0]}: a click [u, v] is required; " + _hint("none"))


VERBS = r"^(?:(?:please|pick up|pick|put|place|move|push|take|bring|set|drop|stack|lift|grab)\s+)*"


def _noun_phrase(text: str) -> str:
    """A phrase without its leading verb and article ("put the red cube" -> "red cube")."""
    return re.sub(r"^(?:the|a|an|this|that)\s+", "", re.sub(VERBS, "", text.strip())).strip()


def split_instruction(prompt: str) -> tuple[str, str]:
    """(object phrase, target phrase) of "verb the OBJECT <placing preposition> the TARGET", without verbs
    and articles ("put the red cube in the blue bowl" -> ("red cube", "blue bowl"))."""
    text = " " + re.sub(r"[^a-z ]+", " ", str(prompt).lower()) + " "
    text = re.sub(r" +", " ", text)
    hits = [(text.find(p), p) for p in PLACING if text.find(p) > 0]
    if not hits:
        return _noun_phrase(text), ""
    at, prep = min(hits)
    return _noun_phrase(text[:at].split(" and ")[0]), _noun_phrase(text[at + len(prep):])


@dataclass(frozen=True)
class Phrase:
    """What a phrase asks for: colour words, shape words (flat / upright) and the words themselves."""

    text: str
    colours: tuple[str, ...]
    flat: bool | None
    words: tuple[str, ...] = field(default_factory=tuple)
    long: bool = False  # a long thing lying on the table (a banana, a pen): an elongated footprint

    @classmethod
    def parse(cls, text: str) -> Phrase:
        words = tuple(SYNONYMS.get(w, w) for w in text.split())
        nouns = [w.rstrip("s") for w in words]
        colours = [w for w in words if w in COLOURS and w not in NOUN_COLOURS]
        colours += [NOUN_COLOURS[n] for n in nouns if n in NOUN_COLOURS and not colours]
        flat = True if any(n in FLAT for n in nouns) else False if any(n in UPRIGHT for n in nouns) else None
        return cls(text, tuple(dict.fromkeys(colours)), flat, words, any(n in LONG for n in nouns))

    @property
    def usable(self) -> bool:
        """True when the phrase says something the segmented objects can be matched on."""
        return bool(self.colours) or self.flat is not None or self.long


HUES = {"red": 0.0, "orange": 25.0, "yellow": 52.0, "green": 120.0, "blue": 220.0, "purple": 275.0, "pink": 325.0,
        "brown": 25.0}  # degrees; a camera's colour cast moves hues by 10-20 degrees, so matching is soft


def colour_match(word: str, rgb: np.ndarray) -> float:
    """How well an RGB (0-255) colour fits a colour word: 1 at its hue, falling to 0 at 30 degrees off;
    achromatic words (white, grey, black) and low-saturation colours match by name only."""
    import colorsys

    name = colour_name(rgb)
    if word == name:
        return 1.0
    h, sat, val = colorsys.rgb_to_hsv(*(float(c) / 255.0 for c in rgb))
    if word not in HUES or sat < 0.25 or val < 0.2 or (word == "brown") != (val < 0.6 and name in ("brown", "orange")):
        return 0.0
    d = abs(h * 360.0 - HUES[word]) % 360.0
    return max(0.0, 1.0 - min(d, 360.0 - d) / 30.0)


def colour_name(rgb: np.ndarray) -> str:
    """The colour word of an RGB (0-255) colour (hue, saturation and value bins)."""
    import colorsys

    r, g, b = (float(c) / 255.0 for c in rgb)
    h, s, v = colorsys.rgb_to_hsv(r, g, b)
    hue = h * 360.0
    if v < 0.2:
        return "black"
    if s < 0.2:
        return "white" if v > 0.75 else "grey"
    if hue < 15 or hue >= 340:
        return "red" if v > 0.45 or s > 0.6 else "brown"
    if hue < 45:
        return "orange" if v > 0.6 else "brown"
    if hue < 70:
        return "yellow"
    if hue < 170:
        return "green"
    if hue < 255:
        return "blue"
    if hue < 295:
        return "purple"
    return "pink"


@dataclass(frozen=True)
class Candidate:
    """One segmented object: its label, pixel count, colour word, flatness and interior pixel (u, v)."""

    label: int
    pixels: int
    colour: str
    flat: bool
    click: tuple[float, float]
    rgb: tuple[float, float, float] = (0.0, 0.0, 0.0)  # its median colour
    elongation: float = 1.0  # its footprint on the table: long side over short side

    def score(self, phrase: Phrase) -> float:
        """How well it fits the phrase (0: not at all)."""
        fit = max((colour_match(c, np.asarray(self.rgb)) for c in phrase.colours), default=1.0)
        if fit <= 0:
            return 0.0
        s = 2.0 * fit if phrase.colours else 1.0
        if phrase.flat is not None:
            s += 1.0 if self.flat == phrase.flat else -0.5 if phrase.colours else -1.0
        if phrase.long:
            s += 1.0 if self.elongation > 2.0 else -0.5 if phrase.colours else -1.0
        return max(s, 0.0) + 1e-6 * self.pixels  # ties: the larger object


def candidates(image: np.ndarray, labels: np.ndarray, heights: np.ndarray, pixel_size: np.ndarray,
               ground: np.ndarray | None = None, min_share: float = 2e-4) -> list[Candidate]:
    """The objects of a label map (0 = background) as Candidates; `heights` (H, W) above the table,
    `pixel_size` (H, W) the width of each pixel on the surface it sees (depth / fx), `ground` (H, W, 2) the
    points' coordinates along the table (for the footprint's elongation), all in scene units."""
    from scipy.ndimage import distance_transform_edt

    out = []
    min_pixels = max(20, int(min_share * labels.size))
    for lab in np.unique(labels):
        if lab == 0:
            continue
        mask = labels == lab
        n = int(mask.sum())
        if n < min_pixels:
            continue
        ys, xs = np.nonzero(mask)
        top = float(np.percentile(heights[mask], 95))
        width = float(np.hypot(np.ptp(xs), np.ptp(ys)) + 1) * float(np.median(pixel_size[mask]))
        inner = distance_transform_edt(np.pad(mask, 1))[1:-1, 1:-1]
        v, u = np.unravel_index(int(np.argmax(inner)), mask.shape)
        rgb = np.median(image[mask].reshape(-1, 3), axis=0)
        long = 1.0
        if ground is not None:
            g = ground[mask] - ground[mask].mean(axis=0)
            spread = np.sqrt(np.maximum(np.linalg.eigvalsh(np.cov(g.T)), 1e-12))
            long = float(spread[-1] / spread[0])
        out.append(Candidate(int(lab), n, colour_name(rgb), top < 0.35 * width, (float(u), float(v)),  # flat: low, wide
                             tuple(float(c) for c in rgb), long))
    return out


def _best(cands: list[Candidate], phrase: Phrase, exclude: int | None = None) -> Candidate | None:
    scored = [(c.score(phrase), c) for c in cands if c.label != exclude]
    scored = [(s, c) for s, c in scored if s > 0]
    return max(scored, key=lambda sc: sc[0])[1] if scored else None


def ground_words(image: np.ndarray, scene_cfg: Any, prompt: str, clicks: dict[str, Any], grid_cfg: Any = None,
                 segmenter_cfg: Any = None) -> tuple[dict[str, Any], list[str]]:
    """Fill the missing object / target clicks from the instruction's colour and shape words; InputError
    when a phrase names nothing the segmenter found."""
    from md3d.perception.filtering import filter_pointmap
    from md3d.perception.occupancy import GridConfig
    from md3d.perception.plane import support_plane
    from md3d.perception.pointmap import build
    from md3d.perception.segmenters import ConvexitySegmenter
    from md3d.perception.segmenters.convexity import background_planes

    phrases = dict(zip(("object", "target"), (Phrase.parse(p) for p in split_instruction(prompt)), strict=True))
    for part in missing_parts(clicks):
        if not phrases[part].usable:
            raise InputError(f"{part}: the instruction {prompt!r} names no colour or shape md3d can look for in "
                             f"{'its first part' if part == 'object' else 'the part after on/in/to'}; " + _hint("words"))
    cfg = GridConfig.from_any(grid_cfg)
    pm = build(scene_cfg, "scene")(image)
    pm.check_image(image)
    valid = filter_pointmap(pm, cfg.edge_threshold, cfg.min_confidence)
    plane, planes = support_plane(pm, valid, cfg)
    seg = build(segmenter_cfg, "segmenter") if segmenter_cfg is not None else ConvexitySegmenter()
    if not isinstance(seg, ConvexitySegmenter):
        seg = ConvexitySegmenter()  # the label map of every object comes from the convexity segmenter
    labels = seg.label_map(image, pm, valid, plane, background_planes(plane, planes))
    heights = np.where(valid, plane.distance(pm.points), 0.0)
    e1, e2 = plane.basis()
    ground = np.stack([pm.points @ e1, pm.points @ e2], axis=-1)
    cands = candidates(image, labels, heights, np.where(valid, pm.points[..., 2], 0.0) / float(pm.K[0, 0]), ground)
    out, notes, taken = dict(clicks), [], None
    for part in ("object", "target"):
        if out.get(part) is not None:
            continue
        best = _best(cands, phrases[part], exclude=taken)
        if best is None:
            seen = ", ".join(sorted({f"{c.colour}{' flat' if c.flat else ''}" for c in cands})) or "none"
            raise InputError(f"{part}: no segmented object matches {phrases[part].text!r} (objects seen: {seen}); "
                             + _hint("words"))
        out[part] = [best.click[0], best.click[1]]
        taken = best.label if part == "object" else taken
        notes.append(f"{part} '{phrases[part].text}' -> the {best.colour}{' flat' if best.flat else ''} object at "
                     f"[{best.click[0]:.0f}, {best.click[1]:.0f}]")
    return out, notes


BoxFinder = Callable[[np.ndarray, str, np.ndarray], "Sequence[float] | None"]
"""(image, name, image centre) -> the named thing's box [u0, v0, u1, v1], or None when it is not found."""


def ground_qwen(image: np.ndarray, prompt: str, clicks: dict[str, Any],
                grounder: BoxFinder) -> tuple[dict[str, Any], list[str]]:
    """Fill the missing object / target clicks with Qwen-VL boxes (their centres; the object's box too)."""
    h, w = image.shape[:2]
    centre = np.array([w / 2.0, h / 2.0])
    out, notes = dict(clicks), []
    for part, name in zip(("object", "target"), split_instruction(prompt), strict=True):
        if out.get(part) is not None:
            continue
        box = grounder(image, name, centre) if name else None
        if box is None:
            raise InputError(f"{part}: Qwen-VL found no {name!r} in the image; " + _hint("qwen"))
        u, v = (box[0] + box[2]) / 2.0, (box[1] + box[3]) / 2.0
        out[part] = [u, v]
        if part == "object" and out.get("box") is None:
            out["box"] = [float(x) for x in box]
        notes.append(f"{part} '{name}' -> Qwen-VL box [{', '.join(f'{x:.0f}' for x in box)}]")
    return out, notes


def ground_clicks(image: np.ndarray, scene_cfg: Any, prompt: str, clicks: dict[str, Any], grounding: str,
                  grid_cfg: Any = None, segmenter_cfg: Any = None,
                  box_finder: BoxFinder | None = None) -> tuple[dict[str, Any], list[str]]:
    """The clicks with object / target found from `prompt` where missing (and a gripper start above the
    object when none is given), and one note per thing found; the clicks unchanged when none is missing.
    `grounding=qwen` needs `box_finder` (md3d.pipeline.inputs builds it from grounding_model=DIR)."""
    grounding = check_grounding(grounding)
    require_clicks(clicks, grounding)
    notes: list[str] = []
    if missing_parts(clicks):
        if grounding == "qwen":
            if box_finder is None:
                raise InputError("grounding=qwen: give grounding_model=DIR, a local Qwen2-VL / Qwen2.5-VL folder")
            clicks, notes = ground_qwen(image, prompt, clicks, box_finder)
        else:
            clicks, notes = ground_words(image, scene_cfg, prompt, clicks, grid_cfg, segmenter_cfg)
    if clicks.get("gripper") is None and clicks.get("gripper_xyz") is None:
        clicks = {**clicks, "gripper": list(clicks["object"]), "gripper_height": GRIPPER_LIFT}
        notes.append(f"gripper: not given; it starts {GRIPPER_LIFT:g} m above the object (gripper=[u,v] or "
                     "gripper_xyz=[x,y,z] sets it)")
    return clicks, notes
