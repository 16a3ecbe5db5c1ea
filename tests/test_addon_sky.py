"""Bake Sky in Blender: the world shows exactly the kernel's sky, the sun lamp carries
exactly the kernel's sun, the cache is reused, and the user's own data is untouched.

One small bake (64×32) is shared by the module; the tests inspect it.
"""
import math
import os

import bpy
import mathutils
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

pytestmark = pytest.mark.blender

from addon_helpers import addon_module, enable_addon, reset_scene  # noqa: E402

WIDTH = 64
SUN_ELEVATION_DEG = 20.0
SUN_AZIMUTH_DEG = 120.0


def _user_data(scene):
    """A user's own world (set on the scene), point lamp and material."""
    world = bpy.data.worlds.new("My World")
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.1, 0.2, 0.3, 1.0)
    scene.world = world
    lamp = bpy.data.objects.new("My Lamp", bpy.data.lights.new("My Lamp", "POINT"))
    lamp.data.energy = 123.0
    lamp.data.color = (0.9, 0.5, 0.1)
    scene.collection.objects.link(lamp)
    material = bpy.data.materials.new("My Material")
    material.diffuse_color = (0.2, 0.4, 0.6, 1.0)
    material.use_fake_user = True


def _equirect_directions(height, width):
    """World directions of pixel centres, row 0 = zenith, in Blender's equirectangular
    mapping (Cycles ``direction_to_equirectangular``: u = ½ − atan2(y, x)/2π,
    v = ½ + asin(z)/π, with v = 1 at the top row)."""
    v = 1.0 - (np.arange(height) + 0.5) / height
    u = (np.arange(width) + 0.5) / width
    elevation = (v - 0.5) * math.pi
    azimuth = math.pi * (1.0 - 2.0 * u)
    el, az = np.meshgrid(elevation, azimuth, indexing="ij")
    return np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=-1)


@pytest.fixture(scope="module")
def baked():
    enable_addon()
    scene = reset_scene()
    _user_data(scene)
    settings_ = scene.skyaddon
    settings_.sky_model = "PHYSICAL"
    settings_.atmosphere_preset = "earth-clear"
    settings_.texture_size = "EXPLICIT"
    settings_.texture_width = WIDTH
    settings_.sun_elevation_deg = SUN_ELEVATION_DEG
    settings_.sun_azimuth_deg = SUN_AZIMUTH_DEG
    assert bpy.ops.skyaddon.bake_sky() == {"FINISHED"}
    sky_world = addon_module("skyaddon.sky")
    again = sky_world.bake_and_apply_sky(bpy.context)     # nothing changed
    # The kernel called directly with the same arguments: the reference for the pixels.
    sky = addon_module("kernels.sky")
    model, sun_dir, width, height, kwargs = sky_world.bake_arguments(scene)
    reference = sky.bake_equirect(model, sun_dir, width, height, **kwargs)
    return scene, again, reference


def _environment_node(world):
    nodes = [n for n in world.node_tree.nodes if n.bl_idname == "ShaderNodeTexEnvironment"]
    assert len(nodes) == 1
    return nodes[0]


def test_world_environment_points_at_an_existing_exr_in_the_user_cache(baked):
    scene, result, _ = baked
    paths = addon_module("skyaddon.paths")
    world = scene.world
    assert world.name == "Sky World" and world.get("skyaddon_role") == "sky_world"
    env = _environment_node(world)
    assert env.projection == "EQUIRECTANGULAR"
    path = bpy.path.abspath(env.image.filepath)
    assert path == result["image_path"] and os.path.isfile(path) and path.endswith(".exr")
    assert paths.is_extension_cache(path)
    # Environment -> Background -> World Output (the texture really is what renders).
    background = env.outputs["Color"].links[0].to_node
    assert background.bl_idname == "ShaderNodeBackground"
    assert background.inputs["Strength"].default_value == 1.0
    output = background.outputs["Background"].links[0].to_node
    assert output.bl_idname == "ShaderNodeOutputWorld" and output.is_active_output


def test_exr_pixels_equal_the_kernel_output(baked):
    scene, _, reference = baked
    image = _environment_node(scene.world).image
    width, height = image.size
    assert (width, height) == (WIDTH, WIDTH // 2)
    assert image.colorspace_settings.name == "Linear Rec.709"
    # Blender stores rows bottom-up, RGBA; the kernel's row 0 is the zenith row.
    pixels = np.empty(width * height * 4, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    blender_rgb = pixels.reshape(height, width, 4)[::-1, :, :3]
    kernel_rgb = np.asarray(reference.image, dtype=np.float32)
    np.testing.assert_allclose(blender_rgb, kernel_rgb, rtol=1e-6, atol=1e-12)
    assert np.all(kernel_rgb >= 0) and kernel_rgb[: height // 2].max() > 0


def test_sun_lamp_carries_the_kernel_sun(baked):
    scene, result, reference = baked
    sun_obj = bpy.data.objects["Sky Sun"]
    assert sun_obj.get("skyaddon_role") == "sky_sun" and sun_obj.name in scene.objects
    light = sun_obj.data
    assert light.type == "SUN"
    sun = reference.sun
    assert light.energy == pytest.approx(sun.irradiance_w_m2, rel=1e-6)
    assert tuple(light.color) == pytest.approx(tuple(sun.color_rgb), rel=1e-6, abs=1e-7)
    assert light.angle == pytest.approx(sun.angular_diameter_rad, rel=1e-6)
    # A sun lamp shines along its -Z: +Z must point at the sun, the direction asked for.
    sky = addon_module("kernels.sky")
    expected = np.asarray(sky.sun_direction(SUN_ELEVATION_DEG, SUN_AZIMUTH_DEG))
    bpy.context.view_layer.update()
    toward_sun = np.asarray(sun_obj.matrix_world.to_3x3() @ mathutils.Vector((0, 0, 1)))
    np.testing.assert_allclose(toward_sun, expected, atol=1e-6)
    np.testing.assert_allclose(np.asarray(sun.direction), expected, atol=1e-9)
    # Blender's Sun Position add-on measures elevation from the horizon.
    assert math.degrees(math.asin(expected[2])) == pytest.approx(SUN_ELEVATION_DEG)


def test_the_texture_is_aligned_with_the_sun(baked):
    """Aerosols scatter forward, so without the sun disc the brightest sky lies around
    the sun: read through Blender's equirectangular mapping it must be near the lamp."""
    scene, _, reference = baked
    image = np.asarray(reference.image, dtype=np.float64)
    luminance = image @ np.asarray(addon_module("kernels.colour_space").luminance_weights(
        "Linear Rec.709"))
    height, width = luminance.shape
    directions = _equirect_directions(height, width)
    brightest = directions[np.unravel_index(np.argmax(luminance), luminance.shape)]
    sun_dir = np.asarray(reference.sun.direction)
    angle = math.degrees(math.acos(np.clip(brightest @ sun_dir, -1, 1)))
    assert angle < 20.0, f"brightest sky {angle:.1f} deg from the sun"
    # ... and the sky opposite the sun, at the same elevation, is dimmer.
    toward = np.argmax(directions.reshape(-1, 3) @ sun_dir)
    away_dir = sun_dir * np.array([-1, -1, 1])
    away = np.argmax(directions.reshape(-1, 3) @ away_dir)
    assert luminance.ravel()[toward] > luminance.ravel()[away]


def test_film_exposure_maps_the_sky_mean_to_middle_grey(baked):
    scene, result, reference = baked
    image = np.asarray(reference.image, dtype=np.float64)
    height = image.shape[0]
    latitude = math.pi / 2 - (np.arange(height) + 0.5) * math.pi / height
    upper = latitude > 0
    weights = addon_module("kernels.colour_space").luminance_weights("Linear Rec.709")
    y = (image @ np.asarray(weights))[upper].mean(axis=1)
    mean_y = (y * np.cos(latitude[upper])).sum() / np.cos(latitude[upper]).sum()
    assert result["mean_luminance_cd_m2"] == pytest.approx(683.0 * mean_y, rel=1e-6)
    assert scene.view_settings.exposure == pytest.approx(math.log2(0.18 / mean_y), abs=1e-5)
    # A clear sky 20° after sunrise is thousands of cd/m²: the film must darken it.
    assert 100.0 < result["mean_luminance_cd_m2"] < 30000.0
    assert -12.0 < scene.view_settings.exposure < 0.0


def test_user_world_lights_and_materials_are_untouched(baked):
    scene, result, _ = baked
    mine = bpy.data.worlds["My World"]
    assert result["replaced_world"] is None    # the second bake found Sky World already set
    assert mine.use_fake_user                  # kept in the file after losing the scene
    assert tuple(mine.node_tree.nodes["Background"].inputs["Color"].default_value) == \
        pytest.approx((0.1, 0.2, 0.3, 1.0))
    assert sorted(w.name for w in bpy.data.worlds) == ["My World", "Sky World"]
    lamp = bpy.data.objects["My Lamp"].data
    assert lamp.type == "POINT" and lamp.energy == pytest.approx(123.0)
    assert tuple(lamp.color) == pytest.approx((0.9, 0.5, 0.1))
    assert sorted(o.name for o in bpy.data.objects) == ["My Lamp", "Sky Sun"]
    assert tuple(bpy.data.materials["My Material"].diffuse_color) == \
        pytest.approx((0.2, 0.4, 0.6, 1.0))


def test_rebake_reuses_the_cache_and_a_change_rebakes(baked):
    scene, result, _ = baked
    sky_world = addon_module("skyaddon.sky")
    assert result["reused_cache"]
    assert sky_world.sky_status(scene) == "BAKED"
    mtime = os.stat(result["image_path"]).st_mtime_ns
    again = sky_world.bake_and_apply_sky(scene)
    assert again["reused_cache"] and again["image_path"] == result["image_path"]
    assert os.stat(result["image_path"]).st_mtime_ns == mtime
    assert again["sun"] == result["sun"]
    scene.skyaddon.sun_elevation_deg = 35.0
    assert sky_world.sky_status(scene) == "OUT_OF_DATE"
    changed = sky_world.bake_and_apply_sky(scene)
    try:
        assert not changed["reused_cache"] and changed["image_path"] != result["image_path"]
        assert bpy.data.objects["Sky Sun"].data.energy > again["sun"]["irradiance_w_m2"]
        # Our previous image data-block is dropped once nothing uses it; one world remains.
        sky_images = [i for i in bpy.data.images if i.get("skyaddon_role") == "sky_image"]
        assert len(sky_images) == 1
        assert len([w for w in bpy.data.worlds if w.get("skyaddon_role")]) == 1
        os.remove(changed["image_path"])
        assert sky_world.sky_status(scene) == "MISSING_FILE"
    finally:
        scene.skyaddon.sun_elevation_deg = SUN_ELEVATION_DEG
        sky_world.bake_and_apply_sky(scene)


def test_other_multiple_scattering_tables_rebake(baked, monkeypatch):
    """The bake's inputs hold everything its multiple-scattering tables are made with (sizes,
    gather, the grid's constants), not only the method and orders: a bake made with other
    tables (an older default grid) is out of date, not reused."""
    scene, result, _ = baked
    sky_world = addon_module("skyaddon.sky")
    inputs = addon_module("skyaddon.sky.inputs")
    ms_grid = addon_module("kernels.sky.ms_grid")
    tables = inputs.sky_inputs(scene)["multiple_scattering_tables"]
    assert tables["method"] == "accurate" and tables["table_size"] == ms_grid.TableSize().as_dict()
    assert tables["grid"] == ms_grid.signature()
    assert sky_world.sky_status(scene) == "BAKED"
    monkeypatch.setattr(ms_grid, "SUN_OFFSET_BUMPS", ms_grid.SUN_OFFSET_BUMPS[:1])
    assert sky_world.sky_status(scene) == "OUT_OF_DATE"


def test_sun_from_a_lamp_follows_its_rotation(baked):
    scene, _, _ = baked
    sky_world = addon_module("skyaddon.sky")
    lamp = bpy.data.objects.new("User Sun", bpy.data.lights.new("User Sun", "SUN"))
    scene.collection.objects.link(lamp)
    try:
        lamp.rotation_euler = (math.radians(60.0), 0.0, math.radians(30.0))
        bpy.context.view_layer.update()
        scene.skyaddon.sun_source = "LAMP"
        scene.skyaddon.sun_lamp = lamp
        expected = np.asarray(lamp.matrix_world.to_3x3() @ mathutils.Vector((0, 0, 1)))
        np.testing.assert_allclose(sky_world.sun_direction_for(scene), expected, atol=1e-6)
        # The user's lamp is read, never written.
        assert tuple(lamp.rotation_euler) == pytest.approx((math.radians(60.0), 0.0,
                                                            math.radians(30.0)))
        scene.skyaddon.sun_lamp = None
        with pytest.raises(RuntimeError, match="Bake Sky failed.*sun_lamp"):
            bpy.ops.skyaddon.bake_sky()
    finally:
        scene.skyaddon.sun_source = "MANUAL"
        scene.skyaddon.sun_lamp = None
        bpy.data.objects.remove(lamp)


@settings(max_examples=60, deadline=None)
@given(elevation=st.floats(-89.0, 89.0), azimuth=st.floats(0.0, 359.999))
def test_lamp_angles_invert_the_kernel_sun_direction(elevation, azimuth):
    enable_addon()
    convert = addon_module("skyaddon.convert")
    sky = addon_module("kernels.sky")
    direction = sky.sun_direction(elevation, azimuth)
    el, az = convert.sun_angles_deg(direction)
    assert el == pytest.approx(elevation, abs=1e-6)
    assert math.cos(math.radians(az - azimuth)) == pytest.approx(1.0, abs=1e-9)


def test_bad_atmosphere_is_reported_naming_the_field(baked):
    scene, _, _ = baked
    scene.skyaddon.atmosphere_preset = "no-such-atmosphere"
    try:
        with pytest.raises(RuntimeError, match="Bake Sky failed.*atmosphere_preset.*no-such"):
            bpy.ops.skyaddon.bake_sky()
    finally:
        scene.skyaddon.atmosphere_preset = "earth-clear"


def test_preetham_model_bakes_and_applies(baked):
    scene, _, _ = baked
    sky_world = addon_module("skyaddon.sky")
    scene.skyaddon.sky_model = "PREETHAM"
    try:
        result = sky_world.bake_and_apply_sky(scene)
        assert result["inputs"]["model"] == "PREETHAM" and "turbidity" in result["inputs"]
        assert os.path.isfile(result["image_path"])
        assert bpy.data.objects["Sky Sun"].data.energy > 0
        assert math.isfinite(scene.view_settings.exposure)
    finally:
        scene.skyaddon.sky_model = "PHYSICAL"


def test_a_sky_too_large_for_memory_is_refused_with_the_bytes(baked, monkeypatch):
    scene, _, _ = baked
    sky_world = addon_module("skyaddon.sky")
    monkeypatch.setattr(addon_module("kernels.common"), "memory_limit_bytes", lambda: 1024 ** 2)
    scene.skyaddon.texture_width = 4096
    try:
        with pytest.raises(RuntimeError, match=r"Bake Sky failed.*texture_width.*\d+ bytes"):
            bpy.ops.skyaddon.bake_sky()
        # Nothing was half-applied: the world still shows the last good bake.
        assert os.path.isfile(bpy.path.abspath(_environment_node(scene.world).image.filepath))
        assert _environment_node(scene.world).image.size[0] == WIDTH
    finally:
        scene.skyaddon.texture_width = WIDTH
