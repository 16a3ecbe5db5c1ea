"""The scene builder in Blender: what `skyaddon render --scene ...` assembles before baking.

No bake and no render here (those are in test_render_default_scene.py): the checks are
that the Blender data matches the spec exactly — the camera looks where the spec says
with the field of view its lens gives, the city mesh is the layout placed in the world,
the clouds are the add-on's metaball proxies with the spec's presets and seeds, and the
sky settings carry the spec's sun.
"""
import math

import numpy as np
import pytest

from addon_helpers import addon_module, enable_addon, reset_scene

pytestmark = pytest.mark.blender


@pytest.fixture(scope="module")
def modules():
    enable_addon()
    return addon_module("skyaddon.scenes"), addon_module("skyaddon.scenes.city")


@pytest.fixture
def built(modules):
    scenes, _city = modules
    scene = reset_scene()
    spec = scenes.load_scene_spec("skyline-sunset")
    summary = scenes.build_scene(spec, scene)
    return scene, spec, summary


def test_objects_of_the_default_scene(built):
    scene, spec, summary = built
    names = {obj.name for obj in scene.objects}
    assert {"Ground", "Streets", "Blocks", "Buildings", "River", "Camera"} <= names
    assert scene.camera.name == "Camera"
    assert len(summary["clouds"]) == len(spec.clouds) == 4
    assert summary["buildings"] == spec.city.blocks_x * spec.city.blocks_y * spec.city.lots_per_block ** 2


def test_sky_settings_carry_the_spec(built):
    scene, spec, _summary = built
    settings = scene.skyaddon
    assert settings.sky_model == "PHYSICAL"
    assert settings.atmosphere_preset == spec.sky.atmosphere
    assert settings.sun_source == "MANUAL"
    assert settings.sun_elevation_deg == pytest.approx(spec.sky.sun_elevation_deg)
    assert settings.sun_azimuth_deg == pytest.approx(spec.sky.sun_azimuth_deg)
    assert settings.aerosol_density == pytest.approx(dict(spec.sky.density_multipliers)["aerosol"])
    assert settings.ground_albedo == pytest.approx(spec.sky.ground_albedo)


def test_camera_looks_at_the_target_with_the_lens_field_of_view(built):
    scene, spec, _summary = built
    camera = scene.camera
    matrix = np.array(camera.matrix_world)
    view = -matrix[:3, 2]                         # a Blender camera looks down its -Z axis
    expected = np.subtract(spec.camera.look_at_m, spec.camera.location_m)
    assert np.dot(view, expected / np.linalg.norm(expected)) == pytest.approx(1.0, abs=1e-6)
    assert matrix[2, 0] == pytest.approx(0.0, abs=1e-6)   # camera X axis level: no roll
    np.testing.assert_allclose(matrix[:3, 3], spec.camera.location_m, atol=1e-4)
    horizontal_fov = 2 * math.atan(spec.camera.sensor_width_mm / 2 / spec.camera.focal_length_mm)
    assert camera.data.angle_x == pytest.approx(horizontal_fov, rel=1e-6)


def test_city_mesh_is_the_layout_rotated_into_place(built, modules):
    _scenes, city = modules
    scene, spec, summary = built
    layout = city.layout_city(spec.city)
    mesh = scene.objects["Buildings"].data
    assert len(mesh.vertices) == 8 * len(layout.boxes)
    assert len(mesh.polygons) == 5 * len(layout.boxes)
    assert {"facade_color", "building_random"} <= set(mesh.attributes.keys())
    lower, upper = np.array(summary["city_bounds_m"])
    assert lower[2] == pytest.approx(0.0) and upper[2] == pytest.approx(layout.heights_m.max())
    # Rotation by +90° about Z then a move to center_m: local (x, y) -> (cx - y, cy + x).
    assert spec.city.rotation_z_deg == 90.0
    cx, cy = spec.city.center_m
    x0 = np.min(layout.boxes[:, 0] - layout.boxes[:, 2] / 2)
    x1 = np.max(layout.boxes[:, 0] + layout.boxes[:, 2] / 2)
    y0 = np.min(layout.boxes[:, 1] - layout.boxes[:, 3] / 2)
    y1 = np.max(layout.boxes[:, 1] + layout.boxes[:, 3] / 2)
    np.testing.assert_allclose(lower[:2], [cx - y1, cy + x0], atol=1e-3)
    np.testing.assert_allclose(upper[:2], [cx - y0, cy + x1], atol=1e-3)


def test_the_city_stands_between_the_camera_and_the_sun(built):
    """The silhouette the reference photo shows: the sun sets behind the skyline."""
    scene, spec, summary = built
    lower, upper = np.array(summary["city_bounds_m"])
    camera = np.array(spec.camera.location_m)
    azimuth = math.radians(spec.sky.sun_azimuth_deg)
    toward_sun = np.array([math.sin(azimuth), math.cos(azimuth)])
    # Walk along the sun's azimuth from the camera: the ray enters the city's footprint.
    distances = np.linspace(0, 20000, 4001)
    points = camera[:2] + distances[:, None] * toward_sun
    inside = np.all((points >= lower[:2]) & (points <= upper[:2]), axis=1)
    assert inside.any()
    nearest = distances[inside][0]
    # ... and the tallest towers subtend more than the sun's elevation from here.
    assert math.degrees(math.atan((upper[2] - camera[2]) / nearest)) > spec.sky.sun_elevation_deg


def test_clouds_are_metaball_proxies_with_the_spec_presets(built):
    scene, spec, summary = built
    for name, cloud in zip(summary["clouds"], spec.clouds):
        obj = scene.objects[name]
        assert obj.type == "META" and obj.hide_render
        settings = obj.skyaddon_cloud
        assert settings.is_cloud and settings.preset == cloud.preset and settings.seed == cloud.seed
        np.testing.assert_allclose(obj.location, cloud.location_m, atol=1e-3)
        assert "Clouds" in [c.name for c in obj.users_collection]


def test_without_clouds_builds_none(modules):
    scenes, _city = modules
    scene = reset_scene()
    summary = scenes.build_scene(scenes.load_scene_spec("midday"), scene, with_clouds=False)
    assert summary["clouds"] == []
    assert not [o for o in scene.objects if o.type == "META"]


def test_unknown_density_species_is_refused_by_name(modules):
    scenes, _city = modules
    spec = scenes.parse_scene_spec({"name": "x", "sky": {"density_multipliers": {"dust": 2.0}}})
    with pytest.raises(ValueError, match="sky.density_multipliers.dust"):
        scenes.build_scene(spec, reset_scene())


def test_an_open_blend_renders_at_its_own_resolution_and_the_sky_is_baked_for_it(tmp_path):
    """--blend: the file's resolution is the render's, so the auto sky texture (sized from
    the camera and the resolution before the bake) is the one the render needs."""
    enable_addon()
    pipeline = addon_module("skyaddon.pipeline")
    sky = addon_module("skyaddon.sky")
    import bpy
    scene = reset_scene()
    camera = bpy.data.objects.new("Shot Camera", bpy.data.cameras.new("Shot Camera"))
    camera.data.lens = 18.0
    camera.rotation_euler = (math.pi / 2, 0.0, 0.0)
    scene.collection.objects.link(camera)
    scene.camera = camera
    scene.render.resolution_x, scene.render.resolution_y = 320, 200
    request = pipeline.RenderRequest(use_open_file=True, quality="preview", out_dir=str(tmp_path))
    plan = pipeline.validate(request)
    scene, _built = pipeline.build(request, plan)
    baked_for = sky.texture_size(scene)          # what Bake Sky bakes (the sky stage)
    pipeline.setup_render(scene, request, plan, False)
    assert (scene.render.resolution_x, scene.render.resolution_y) == (320, 200)
    assert sky.texture_size(scene) == baked_for


def test_seed_and_voxel_size_overrides_reach_the_cloud_fields(tmp_path):
    """--seed and --voxel-size apply to a scene's cloud fields as to its clouds: the field's
    seed (another population) and an explicit voxel size for every cloud of it."""
    enable_addon()
    pipeline = addon_module("skyaddon.pipeline")
    reset_scene()
    default = pipeline.RenderRequest(scene_name="cumulus-field-afternoon", quality="preview", out_dir=str(tmp_path))
    scene, _built = pipeline.build(default, pipeline.validate(default))
    fields = [o.skyaddon_field for o in scene.objects if o.skyaddon_field.is_field]
    assert len(fields) == 1 and fields[0].voxel_size_auto and fields[0].seed == 1
    reset_scene()
    request = pipeline.RenderRequest(scene_name="cumulus-field-afternoon", quality="preview", out_dir=str(tmp_path),
                                     seed=17, voxel_size_m=60.0)
    scene, _built = pipeline.build(request, pipeline.validate(request))
    fields = [o.skyaddon_field for o in scene.objects if o.skyaddon_field.is_field]
    assert len(fields) == 1
    assert fields[0].seed == 17 and not fields[0].voxel_size_auto
    assert fields[0].voxel_size_m == pytest.approx(60.0)
