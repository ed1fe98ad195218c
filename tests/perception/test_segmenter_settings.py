"""Every segmenter takes one typed, frozen settings object built once from its conf/segmenter/ preset (the
only place a value is written); an unknown or mistyped setting is an InputError naming it."""

from __future__ import annotations

import dataclasses

import pytest

from md3d.errors import InputError
from md3d.utils.registry import names, preset, settable_keys


def _classes(name: str):
    from md3d.perception.segmenters import ConvexitySegmenter, GeometricSegmenter, SamSegmenter
    from md3d.perception.segmenters.convexity import ConvexitySettings
    from md3d.perception.segmenters.geometric import GeometricSettings
    from md3d.perception.segmenters.sam import SamSettings

    return {"convexity": (ConvexitySegmenter, ConvexitySettings), "geometric": (GeometricSegmenter, GeometricSettings),
            "sam": (SamSegmenter, SamSettings)}[name]


@pytest.mark.parametrize("name", names("segmenter"))
def test_the_settings_are_the_presets_keys_and_hold_no_value(name):
    _, settings = _classes(name)
    fields = dataclasses.fields(settings)
    assert {f.name for f in fields} == set(settable_keys("segmenter", name))
    assert all(f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING for f in fields)


@pytest.mark.parametrize("name", names("segmenter"))
def test_a_segmenter_built_by_hydra_has_the_presets_settings(name, hydra_compose):
    from hydra.utils import instantiate

    segmenter_cls, settings = _classes(name)
    extra = ["segmenter.model_dir=w"] if name == "sam" else []
    cfg = hydra_compose("perception", ["image=x.png", "object=[1,2]", "target=[3,4]", f"segmenter={name}", *extra])
    built = instantiate(cfg.segmenter)
    assert isinstance(built, segmenter_cls) and isinstance(built.settings, settings)
    shipped = {k: v for k, v in preset("segmenter", name).items() if not k.startswith("_")}
    assert dataclasses.asdict(built.settings) == {**shipped, **({"model_dir": "w"} if name == "sam" else {})}
    assert dataclasses.asdict(segmenter_cls().settings) == shipped  # the preset without Hydra too


@pytest.mark.parametrize(("name", "change", "match"), [
    ("geometric", {"cell_sise": 1.0}, "segmenter: unknown key.*cell_sise"),
    ("geometric", {"cell_size": "big"}, "segmenter.cell_size"),
    ("geometric", {"click_radius": 2.5}, "segmenter.click_radius"),
    ("geometric", {"close_holes": "yes"}, "segmenter.close_holes"),
    ("sam", {"multimask": "yes"}, "segmenter.multimask"),
    ("sam", {"checkpoint": "w"}, "segmenter: unknown key.*checkpoint"),
])
def test_a_bad_setting_is_an_input_error_naming_it(name, change, match):
    segmenter_cls, _ = _classes(name)
    with pytest.raises(InputError, match=match):
        segmenter_cls(**change)


def test_a_curation_preset_lays_its_keys_over_the_segmenters_preset(hydra_compose):
    """conf/curate/segmenter/geometric.yaml sets three keys; the others are conf/segmenter/geometric.yaml's."""
    from hydra.utils import instantiate

    built = instantiate(hydra_compose("geometric", group="curate/segmenter"))
    shipped = preset("segmenter", "geometric")
    assert built.settings.cell_size == 1.0
    assert (built.settings.close_holes, built.settings.background_share) == (shipped["close_holes"],
                                                                             shipped["background_share"])
