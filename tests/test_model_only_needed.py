"""Model only what the scene needs: one test per rule of the add-on.

* an "Auto" sky texture is sized from the camera's field of view and render width
  (texel ≤ one central pixel), capped by the quality level;
* an auto cloud voxel projects to one pixel at the cloud's nearest point; an explicit
  voxel size wins;
* atmosphere species whose effect is below (half) the sky tolerance are left out of the
  bake, and the bake's parameters and the pipeline report say which;
* no Volume objects and no volume bounces when there are no clouds;
* nothing re-bakes when nothing that affects the result changed, and a change that does
  (the render width under an auto texture or voxel size) re-bakes;
* a sky tolerance picks the measured settings of ``choose_sky_quality`` and the bake
  stays within it against the converged sky.
"""
import math

import bpy
import numpy as np
import pytest
from hypothesis import given, settings as hypothesis_settings, strategies as st

pytestmark = pytest.mark.blender

from addon_helpers import addon_module, enable_addon, reset_scene  # noqa: E402

from kernels import quality_model, scene_needs  # noqa: E402


@pytest.fixture(scope="module")
def addon():
    enable_addon()
    return {name: addon_module(f"skyaddon.{module}") for name, module in
            (("sky_world", "sky"), ("cloud_objects", "clouds"), ("render_setup", "render_setup"),
             ("scene_fit", "scene_fit"), ("convert", "convert"), ("pipeline", "pipeline"), ("cli", "cli"))}


def _camera_scene(width=320, height=200, lens_mm=35.0, location=(0.0, 0.0, 0.0)):
    scene = reset_scene()
    data = bpy.data.cameras.new("Camera")
    data.lens = lens_mm
    data.sensor_width = 36.0
    data.clip_end = 1e6
    camera = bpy.data.objects.new("Camera", data)
    camera.location = location
    camera.rotation_euler = (math.pi / 2, 0.0, 0.0)   # level, looking north (+Y)
    scene.collection.objects.link(camera)
    scene.camera = camera
    scene.render.resolution_x = width
    scene.render.resolution_y = height
    scene.render.resolution_percentage = 100
    bpy.context.view_layer.update()
    return scene


def _blender_horizontal_fov(scene):
    """Horizontal FOV from Blender's own camera frame (view_frame corners in camera space)."""
    frame = scene.camera.data.view_frame(scene=scene)
    xs = [v.x for v in frame]
    z = abs(frame[0].z)
    return math.atan(max(xs) / z) - math.atan(min(xs) / z)


@pytest.mark.parametrize("width,height,fit", [(320, 200, "AUTO"), (200, 320, "AUTO"), (300, 300, "VERTICAL")])
def test_camera_fov_matches_blenders_frame(addon, width, height, fit):
    scene = _camera_scene(width, height)
    scene.camera.data.sensor_fit = fit
    scene.camera.data.sensor_height = 24.0
    assert addon["convert"].horizontal_fov_rad(scene) == pytest.approx(_blender_horizontal_fov(scene), rel=1e-6)


@hypothesis_settings(max_examples=40, deadline=None)
@given(width=st.integers(1, 16384), height=st.integers(1, 16384), lens=st.floats(1.0, 5000.0),
       fit=st.sampled_from(["AUTO", "HORIZONTAL", "VERTICAL"]), quality=st.sampled_from(["preview", "reference"]))
def test_auto_texture_never_coarser_than_a_pixel_unless_capped(addon, width, height, lens, fit, quality):
    """Any camera and resolution: FOV equals Blender's, the texture is even, 2:1, within the
    cap, and its texel is no larger than the central pixel unless the cap is reached."""
    scene = bpy.context.scene
    if scene.camera is None:
        scene = _camera_scene()
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.camera.data.lens = lens
    scene.camera.data.sensor_fit = fit
    scene.skyaddon.texture_size = "AUTO"
    scene.skyaddon.quality = quality
    fov = addon["convert"].horizontal_fov_rad(scene)
    assert fov == pytest.approx(_blender_horizontal_fov(scene), rel=1e-6)
    cap = {"preview": 1024, "reference": 4096}[quality]
    tex_w, tex_h = addon["sky_world"].texture_size(scene)
    assert tex_w % 2 == 0 and tex_h * 2 == tex_w and 16 <= tex_w <= cap
    if tex_w < cap:
        assert 2 * math.pi / tex_w <= 2 * math.atan(math.tan(fov / 2) / width) * (1 + 1e-9)


def test_auto_sky_texture_follows_camera_and_resolution(addon):
    sky_world = addon["sky_world"]
    scene = _camera_scene(120, 75)
    scene.skyaddon.texture_size = "AUTO"
    scene.skyaddon.quality = "preview"           # caps the width at 1024
    fov = _blender_horizontal_fov(scene)
    width, height = sky_world.texture_size(scene)
    assert (width, height) == scene_needs.sky_texture_size(fov, 120, max_width=1024)
    assert height == width // 2
    # Not capped here: a texel (2π/W at the horizon) is no larger than the central pixel.
    pixel = 2 * math.atan(math.tan(fov / 2) / 120)
    assert width < 1024 and 2 * math.pi / width <= pixel
    # Fewer pixels: a smaller texture; many more: the quality level's cap.
    scene.render.resolution_x, scene.render.resolution_y = 40, 25
    assert sky_world.texture_size(scene)[0] < width
    scene.render.resolution_x, scene.render.resolution_y = 3840, 2400
    assert sky_world.texture_size(scene) == (1024, 512)
    scene.skyaddon.quality = "reference"         # cap 4096
    assert sky_world.texture_size(scene) == (4096, 2048)
    # Explicit wins; no camera: the quality level's width.
    scene.skyaddon.texture_size = "EXPLICIT"
    scene.skyaddon.texture_width = 96
    assert sky_world.texture_size(scene) == (96, 48)
    scene.skyaddon.texture_size = "AUTO"
    scene.camera = None
    assert sky_world.texture_size(scene) == (4096, 2048)


def _cloud(addon, scene, *, distance_m, size_m=400.0, auto=True):
    cloud_objects = addon["cloud_objects"]
    scene.skyaddon.cloud_voxel_size_auto = auto
    proxy = cloud_objects.add_cloud(scene, location_m=(0.0, distance_m, 0.0), size_m=size_m, seed=3)
    bpy.context.view_layer.update()
    return proxy


def test_auto_voxel_is_one_pixel_at_the_nearest_point_and_explicit_wins(addon):
    cloud_objects, scene_fit = addon["cloud_objects"], addon["scene_fit"]
    scene = _camera_scene(64, 40)
    proxy = _cloud(addon, scene, distance_m=900.0)
    description = cloud_objects.cloud_description(proxy)
    low, high = scene_fit.element_bounds_m(description.elements)
    nearest = float(np.linalg.norm(np.clip((0.0, 0.0, 0.0), low, high)))
    assert 0.0 < nearest < 900.0
    extent = float(np.max(high - low))
    fov = _blender_horizontal_fov(scene)
    footprint = nearest * 2 * math.tan(fov / 2) / 64       # one pixel at that distance
    voxel = cloud_objects.effective_voxel_size_m(proxy, scene)
    assert extent / 1024 < voxel / 2 and voxel < extent / 32    # inside the kernel's clamps
    assert voxel == pytest.approx(footprint, rel=1e-5)
    # Twice the pixels: half the voxel (well inside the 32..1024 voxels-across clamp).
    scene.render.resolution_x = 128
    assert cloud_objects.effective_voxel_size_m(proxy, scene) == pytest.approx(voxel / 2, rel=1e-5)
    # The user's explicit voxel size wins.
    proxy.skyaddon_cloud.voxel_size_auto = False
    proxy.skyaddon_cloud.voxel_size_m = 17.0
    assert cloud_objects.effective_voxel_size_m(proxy, scene) == 17.0
    # Add Cloud keeps an explicit size explicit even with the scene default on auto.
    scene.skyaddon.cloud_voxel_size_auto = True
    explicit = cloud_objects.add_cloud(scene, location_m=(0.0, 900.0, 0.0), size_m=300.0, voxel_size_m=12.0)
    assert not explicit.skyaddon_cloud.voxel_size_auto
    assert cloud_objects.effective_voxel_size_m(explicit, scene) == 12.0


def test_cloud_rebakes_only_when_its_voxel_changes(addon):
    cloud_objects = addon["cloud_objects"]
    scene = _camera_scene(40, 25)
    proxy = _cloud(addon, scene, distance_m=350.0, size_m=300.0)
    first = cloud_objects.bake_and_apply_clouds(scene)[0]
    low, high = addon["scene_fit"].element_bounds_m(cloud_objects.cloud_description(proxy).elements)
    assert first["voxel_size_m"] < float(np.max(high - low)) / 32 * 0.9   # clear of the coarsest clamp
    assert first["voxel_size_auto"] and first["voxel_size_m"] == pytest.approx(
        cloud_objects.effective_voxel_size_m(proxy, scene))
    assert cloud_objects.cloud_status(proxy, scene) == "BAKED"
    again = cloud_objects.bake_and_apply_clouds(scene)[0]
    assert again["reused_cache"] and again["path"] == first["path"]
    # A wider render needs finer voxels: out of date, then a new bake.
    scene.render.resolution_x = 60
    assert cloud_objects.cloud_status(proxy, scene) == "OUT_OF_DATE"
    finer = cloud_objects.bake_and_apply_clouds(scene)[0]
    assert not finer["reused_cache"] and finer["voxel_size_m"] == pytest.approx(first["voxel_size_m"] * 40 / 60)
    # With an explicit voxel size the render width no longer matters.
    proxy.skyaddon_cloud.voxel_size_auto = False
    proxy.skyaddon_cloud.voxel_size_m = 30.0
    cloud_objects.bake_and_apply_clouds(scene)
    scene.render.resolution_x = 80
    assert cloud_objects.cloud_status(proxy, scene) == "BAKED"
    assert cloud_objects.bake_and_apply_clouds(scene)[0]["reused_cache"]


def test_sky_rebakes_only_when_an_input_changes(addon):
    sky_world = addon["sky_world"]
    scene = _camera_scene(48, 30)
    scene.skyaddon.sun_elevation_deg = 20.0
    first = sky_world.bake_and_apply_sky(scene)
    assert sky_world.bake_and_apply_sky(scene)["reused_cache"]
    assert sky_world.sky_status(scene) == "BAKED"
    # The exposure and other render settings do not enter the sky: still reused.
    scene.view_settings.exposure = 3.0
    scene.cycles.samples = 5
    assert sky_world.bake_and_apply_sky(scene)["reused_cache"]
    # The render width under an auto texture does: a new, larger bake.
    scene.render.resolution_x = 96
    assert sky_world.sky_status(scene) == "OUT_OF_DATE"
    wider = sky_world.bake_and_apply_sky(scene)
    assert not wider["reused_cache"] and wider["hash"] != first["hash"]
    assert wider["inputs"]["width"] > first["inputs"]["width"]


def test_negligible_species_are_left_out_and_recorded(addon):
    sky_world = addon["sky_world"]
    scene = _camera_scene(48, 30)
    settings = scene.skyaddon
    settings.texture_size = "EXPLICIT"
    settings.texture_width = 64
    settings.sun_elevation_deg = 60.0     # midday: ozone changes the sky by ~3.5 % (docs/TRADEOFFS.md)
    settings.sky_tolerance = 0.0
    full = sky_world.bake_and_apply_sky(scene)
    assert full["neglected_species"] == [] and full["parameters"]["neglected_species"] == []
    settings.sky_tolerance = 0.12          # species budget 6 %: ozone (1.25 × ~3.5 %) goes, air and aerosol stay
    loose = sky_world.bake_and_apply_sky(scene)
    assert loose["neglected_species"] == ["ozone"]
    assert loose["parameters"]["neglected_species"] == ["ozone"]
    assert loose["parameters"]["atmosphere"] is not None
    # Exactly the bake of the same settings with the ozone density set to 0 by hand.
    image = _read_exr(loose["image_path"])
    settings.ozone_density = 0.0
    by_hand = sky_world.bake_and_apply_sky(scene)
    assert by_hand["neglected_species"] == []              # nothing left to drop
    np.testing.assert_array_equal(_read_exr(by_hand["image_path"]), image)
    # The pipeline report records them (cached: the sidecar keeps the list).
    settings.ozone_density = 1.0
    cached = sky_world.bake_and_apply_sky(scene)
    assert cached["reused_cache"] and cached["neglected_species"] == ["ozone"]
    report = addon["pipeline"].scene_needs_report(scene, cached, [])
    assert report["neglected_species"] == ["ozone"] and report["sky_tolerance"] == pytest.approx(0.12)


def _read_exr(path):
    bpy.utils.expose_bundled_modules()
    import OpenImageIO as oiio
    image = oiio.ImageInput.open(path)
    try:
        return np.asarray(image.read_image("float"), dtype=np.float32)[..., :3]
    finally:
        image.close()


def _relative_luminance_error(image, reference):
    """Max over the upper hemisphere of |ΔY|/Y with the bench's floor (1 % of the mean)."""
    weights = np.array([0.2126, 0.7152, 0.0722])
    upper = slice(0, image.shape[0] // 2)
    y, y_ref = image[upper] @ weights, reference[upper] @ weights
    floor = 0.01 * float(y_ref.mean())
    return float(np.max(np.abs(y - y_ref) / np.maximum(y_ref, floor)))


@pytest.mark.parametrize("tolerance", [0.05, 0.1])    # the smallest reachable is ≈ 4.3 % (docs/TRADEOFFS.md)
def test_sky_tolerance_picks_measured_settings_and_stays_within_it(addon, tolerance):
    sky_world = addon["sky_world"]
    scene = _camera_scene(48, 30)
    settings = scene.skyaddon
    settings.texture_size = "EXPLICIT"
    settings.texture_width = 128
    settings.sun_elevation_deg = 30.0
    settings.sky_tolerance = 0.0
    converged = _read_exr(sky_world.bake_and_apply_sky(scene)["image_path"])
    settings.sky_tolerance = tolerance
    result = sky_world.bake_and_apply_sky(scene)
    choice = scene_needs.choose_sky_quality(tolerance / 2)
    assert result["inputs"]["sky_settings"]["wavelengths"] == choice["wavelengths"]
    assert len(result["parameters"]["wavelengths_nm"]) == choice["wavelengths"]
    assert result["parameters"]["view_steps"] == choice["view_steps"]
    assert result["parameters"]["table_zenith"] == choice["table_zenith"]
    assert result["inputs"]["multiple_scattering"] == {"method": choice["multiple_scattering"],
                                                       "orders": choice["orders"]}
    # Never dearer than the converged defaults (32 wavelengths × 32 steps, accurate, its default orders)
    # where they meet the budget, cheaper when loose ...
    combined = scene_needs.combined_rows(quality_model.load_measured_sky_errors(),
                                         quality_model.load_measured_multiple_scattering_errors())
    default = next(r for r in combined if (r["wavelengths"], r["view_steps"], r["table"], r["multiple_scattering"],
                                           r["orders"]) == (32, 32, "default", "accurate",
                                                            quality_model.DEFAULT_ORDERS))
    # The sky gets half the tolerance (the choice above); at 0.05 that budget is 2.5 %, under the
    # defaults' measured 8.3 %, so the chooser must pick finer, dearer settings there.
    if default["relative_max"] <= tolerance / 2:
        assert choice["seconds"] <= default["seconds_c"]
    if tolerance >= 0.1:
        assert choice["seconds"] < default["seconds_c"]
    # ... and within the tolerance of the converged sky.
    error = _relative_luminance_error(_read_exr(result["image_path"]), converged)
    assert error <= tolerance


def test_unreachable_or_bad_tolerance_names_the_option(addon):
    pipeline, cli = addon["pipeline"], addon["cli"]
    args = cli.parse_args(["render", "--sky-tolerance", "0.01"])
    assert pipeline.RenderRequest.from_args(args).sky_tolerance == 0.01
    for value in (-0.1, 2.0, 1e-9):
        request = pipeline.RenderRequest(sky_tolerance=value, out_dir=str(bpy.app.tempdir or "/tmp"))
        with pytest.raises(pipeline.PipelineError, match="--sky-tolerance"):
            pipeline.validate(request)
    with pytest.raises(ValueError, match="sky_tolerance"):
        addon["sky_world"].sky_quality_settings(1e-9)


def test_no_clouds_means_no_volumes_and_no_volume_bounces(addon, tmp_path):
    pipeline, render_setup = addon["pipeline"], addon["render_setup"]
    request = pipeline.RenderRequest(scene_name="skyline-sunset", clouds=False, out_dir=str(tmp_path),
                                     width=32, height=20)
    plan = pipeline.validate(request)
    scene, built = pipeline.build(request, plan)
    assert built["clouds"] == []
    assert not any(obj.type in ("VOLUME", "META") for obj in scene.objects)
    settings = render_setup.apply_quality(scene, addon_module("skyaddon.quality").load_quality("final"))
    assert settings["volume_bounces"] == 0 and scene.cycles.volume_bounces == 0
    assert not settings["has_clouds"]
    # With a baked cloud the level's bounces come back.
    scene.skyaddon.cloud_voxel_size_auto = False
    addon["cloud_objects"].add_cloud(scene, location_m=(-3000.0, 0.0, 1500.0), size_m=200.0, voxel_size_m=20.0)
    addon["cloud_objects"].bake_and_apply_clouds(scene)
    assert render_setup.apply_quality(scene, addon_module("skyaddon.quality").load_quality("final"))["volume_bounces"] == 64
