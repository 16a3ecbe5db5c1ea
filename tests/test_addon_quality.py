"""Quality presets: validated with errors naming the field; applied to Cycles exactly."""
import copy
import os
import tomllib

import bpy
import pytest
from hypothesis import given, settings, strategies as st

pytestmark = pytest.mark.blender

from addon_helpers import addon_module, enable_addon, reset_scene  # noqa: E402


@pytest.fixture(scope="module")
def quality():
    enable_addon()
    return addon_module("skyaddon.quality")


def _raw(quality, name):
    with open(f"{quality.PRESET_DIR}/{name}.toml", "rb") as handle:
        return tomllib.load(handle)


def test_the_three_levels_exist_and_order_by_cost(quality):
    assert quality.list_quality() == ["final", "preview", "reference"]
    preview, final, reference = (quality.load_quality(n) for n in ("preview", "final", "reference"))
    # The issue fixes the two published sizes.
    assert (preview.resolution_x, preview.resolution_y) == (960, 600)
    assert (final.resolution_x, final.resolution_y) == (1920, 1200)
    # Each level spends at least as much as the one below it.
    for lower, higher in ((preview, final), (final, reference)):
        assert higher.samples > lower.samples
        assert higher.volume_bounces >= lower.volume_bounces
        assert higher.sky_texture_width >= lower.sky_texture_width
        # Cloud fields' automatic voxels: never coarser at a higher level.
        assert higher.field_pixels_per_voxel <= lower.field_pixels_per_voxel
        assert higher.field_step_rate <= lower.field_step_rate
    # Only the preview coarsens them; final and reference keep one pixel per voxel.
    assert final.field_pixels_per_voxel == reference.field_pixels_per_voxel == 1.0
    assert final.field_step_rate == reference.field_step_rate == 1.0
    # The reference is unbiased by construction: no clamping, no denoiser.
    assert reference.clamp_direct_display == reference.clamp_indirect_display == 0.0
    assert not reference.denoise


@pytest.mark.parametrize("section,key,bad,message", [
    ("render", "samples", 0, "render.samples"),
    ("render", "samples", 2.5, "render.samples"),
    ("render", "denoise", "yes", "render.denoise"),
    ("light_paths", "volume_bounces", -1, "light_paths.volume_bounces"),
    ("light_paths", "clamp_indirect_display", float("nan"), "light_paths.clamp_indirect_display"),
    ("view", "view_transform", "Flimic", "view.view_transform"),
    ("sky", "texture_width", 8, "sky.texture_width"),
    ("clouds", "field_pixels_per_voxel", 0.0, "clouds.field_pixels_per_voxel"),
])
def test_bad_values_name_the_field(quality, section, key, bad, message):
    data = copy.deepcopy(_raw(quality, "preview"))
    data[section][key] = bad
    with pytest.raises(quality.QualityError, match=message.replace(".", r"\.")):
        quality.parse_quality("preview", data)


def test_missing_and_unknown_keys_are_refused(quality):
    data = copy.deepcopy(_raw(quality, "preview"))
    del data["render"]["samples"]
    with pytest.raises(quality.QualityError, match=r"missing render\.samples"):
        quality.parse_quality("x", data)
    data = copy.deepcopy(_raw(quality, "preview"))
    data["render"]["sampels"] = 3
    with pytest.raises(quality.QualityError, match=r"render\.sampels"):
        quality.parse_quality("x", data)
    with pytest.raises(quality.QualityError, match="unknown preset 'ultra'"):
        quality.load_quality("ultra")
    with pytest.raises(quality.QualityError, match="must be a plain preset name"):
        quality.load_quality("../preview")


def test_the_quality_folder_holds_only_quality_levels(quality, monkeypatch, tmp_path):
    # Every TOML of presets/quality is a valid level; the kernels' measured error table
    # lives next to the kernel that reads it, not among the levels.
    for name in quality.list_quality():
        assert quality.load_quality(name).name == name
    table = addon_module("kernels.quality_model").MEASURED_SKY_ERRORS_PATH
    assert os.path.isfile(table)
    assert os.path.dirname(os.path.abspath(table)) != os.path.abspath(quality.PRESET_DIR)
    # Other TOML data put there is refused by name, never taken for a level silently.
    (tmp_path / "measured_errors.toml").write_text("[meta]\nsituations = []\n")
    monkeypatch.setattr(quality, "PRESET_DIR", str(tmp_path))
    with pytest.raises(quality.QualityError, match="unknown section or key 'meta'"):
        quality.load_quality("measured_errors")


@settings(max_examples=60, deadline=None)
@given(samples=st.one_of(st.integers(-10, 10 ** 9), st.floats(allow_nan=True)),
       bounces=st.integers(-5, 2000))
def test_parse_accepts_exactly_the_valid_range(quality, samples, bounces):
    data = copy.deepcopy(_raw(quality, "final"))
    data["render"]["samples"] = samples
    data["light_paths"]["volume_bounces"] = bounces
    data["light_paths"]["max_bounces"] = 1024      # so only the ranges decide here
    valid_samples = (not isinstance(samples, float) or samples.is_integer()) and \
        samples == samples and 1 <= samples <= 1 << 24
    valid = valid_samples and 0 <= bounces <= 1024
    if valid:
        preset = quality.parse_quality("final", data)
        assert preset.samples == int(samples) and preset.volume_bounces == bounces
    else:
        with pytest.raises(quality.QualityError):
            quality.parse_quality("final", data)


def test_apply_quality_sets_cycles_and_drops_volume_bounces_without_clouds(quality):
    render_setup = addon_module("skyaddon.render_setup")
    scene = reset_scene()
    for name in quality.list_quality():
        preset = quality.load_quality(name)
        result = render_setup.apply_quality(scene, quality.load_quality(name))
        assert scene.render.engine == "CYCLES"
        assert (scene.render.resolution_x, scene.render.resolution_y) == \
            (preset.resolution_x, preset.resolution_y)
        assert scene.cycles.samples == preset.samples
        assert scene.cycles.use_denoising == preset.denoise
        assert scene.cycles.use_light_tree == preset.light_tree
        assert scene.cycles.volume_biased == preset.volume_biased
        assert scene.cycles.volume_step_rate == pytest.approx(preset.volume_step_rate)
        assert scene.cycles.max_bounces == preset.max_bounces
        assert scene.cycles.sample_clamp_indirect == pytest.approx(preset.clamp_indirect_display)
        assert scene.view_settings.view_transform == preset.view_transform
        assert scene.cycles.volume_bounces == 0 and result["has_clouds"] is False
        assert scene.skyaddon.quality == name
        # With clouds the preset's bounces apply; the emissive preview uses a single one.
        render_setup.apply_quality(scene, quality.load_quality(name), has_clouds=True)
        assert scene.cycles.volume_bounces == preset.volume_bounces
        render_setup.apply_quality(scene, quality.load_quality(name), has_clouds=True, emissive_preview=True)
        assert scene.cycles.volume_bounces == 1


def test_apply_quality_detects_clouds_from_volume_objects(quality):
    render_setup = addon_module("skyaddon.render_setup")
    scene = reset_scene()
    volume = bpy.data.objects.new("Some Volume", bpy.data.volumes.new("Some Volume"))
    scene.collection.objects.link(volume)
    result = render_setup.apply_quality(scene, quality.load_quality("preview"))
    assert result["has_clouds"] and scene.cycles.volume_bounces == \
        quality.load_quality("preview").volume_bounces
    volume.hide_render = True
    assert render_setup.apply_quality(scene, quality.load_quality("preview"))["volume_bounces"] == 0


def test_setup_render_operator_applies_and_reports_a_broken_preset(quality, monkeypatch,
                                                                  tmp_path):
    scene = reset_scene()
    assert bpy.ops.skyaddon.setup_render(quality="final") == {"FINISHED"}
    assert scene.render.resolution_x == 1920
    # Without arguments it uses the scene's level.
    scene.skyaddon.quality = "preview"
    assert bpy.ops.skyaddon.setup_render() == {"FINISHED"}
    assert scene.render.resolution_x == 960
    # A broken preset file: the operator cancels with an ERROR report naming the field
    # (bpy.ops turns ERROR reports into RuntimeError).
    (tmp_path / "preview.toml").write_text("[render]\nsamples = 4\n")
    monkeypatch.setattr(quality, "PRESET_DIR", str(tmp_path))
    with pytest.raises(RuntimeError, match=r"Setup Render failed.*missing render\.resolution_x"):
        bpy.ops.skyaddon.setup_render()
    assert scene.render.resolution_x == 960   # nothing half-applied


def test_max_bounces_must_cover_the_volume_bounces(quality):
    """Cycles caps each path at max_bounces: a preset asking for more volume bounces than
    that would silently render darker clouds."""
    data = copy.deepcopy(_raw(quality, "preview"))
    data["light_paths"]["volume_bounces"] = data["light_paths"]["max_bounces"] + 1
    with pytest.raises(quality.QualityError, match=r"light_paths\.max_bounces"):
        quality.parse_quality("preview", data)
    for name in quality.list_quality():
        preset = quality.load_quality(name)
        assert preset.max_bounces >= preset.volume_bounces


def test_clamps_are_display_referred_through_the_film_exposure(quality, monkeypatch, tmp_path):
    """A clamp in display units must become the same clamp after exposure: at -5 EV a
    display value v is the radiance v·2^5, so Cycles' (radiance) clamp scales by 32."""
    render_setup = addon_module("skyaddon.render_setup")
    scene = reset_scene()
    text = open(f"{quality.PRESET_DIR}/preview.toml", encoding="utf-8").read()
    text = text.replace("clamp_indirect_display = 0.0", "clamp_indirect_display = 10.0")
    (tmp_path / "clamped.toml").write_text(text, encoding="utf-8")
    monkeypatch.setattr(quality, "PRESET_DIR", str(tmp_path))
    assert quality.load_quality("clamped").clamp_indirect_display == 10.0
    for exposure in (0.0, -5.0, 3.0):
        scene.view_settings.exposure = exposure
        result = render_setup.apply_quality(scene, quality.load_quality("clamped"))
        expected = 10.0 * 2.0 ** -exposure
        assert scene.cycles.sample_clamp_indirect == pytest.approx(expected, rel=1e-6)
        assert result["clamp_indirect"] == pytest.approx(expected, rel=1e-6)
        # What the clamp means on screen does not change with the exposure.
        assert scene.cycles.sample_clamp_indirect * 2.0 ** exposure == pytest.approx(10.0)


def test_levels_state_their_measured_cost_and_error(quality):
    """Each level carries its measured time and error for the panel: more time buys less
    error; every level ray-marches its volumes (biased), the reference at the finest step
    (null scattering writes negative pixels: docs/TRADEOFFS_CYCLES.md)."""
    levels = [quality.load_quality(n) for n in ("preview", "final", "reference")]
    for lower, higher in zip(levels, levels[1:]):
        assert 0.0 < lower.expected_render_time_s < higher.expected_render_time_s
        assert higher.expected_rms_error < lower.expected_rms_error
    assert all(0.0 < level.expected_rms_error < 1.0 for level in levels)   # fraction of display white
    assert [level.volume_biased for level in levels] == [True, True, True]
    assert levels[2].volume_step_rate < min(levels[0].volume_step_rate, levels[1].volume_step_rate)
    data = copy.deepcopy(_raw(quality, "preview"))
    data["expected"]["rms_error"] = -0.1
    with pytest.raises(quality.QualityError, match=r"expected\.rms_error"):
        quality.parse_quality("preview", data)
    data = copy.deepcopy(_raw(quality, "preview"))
    data["light_paths"]["volume_biased"] = 1
    with pytest.raises(quality.QualityError, match=r"light_paths\.volume_biased"):
        quality.parse_quality("preview", data)
