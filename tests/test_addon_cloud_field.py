"""Cloud fields in Blender (skyaddon/clouds/fields.py, operators/cloud_field.py): a plane or
an empty as the region, Bake Clouds baking only what the camera sees and only what changed,
Make Editable, the ice phase of cirrus in Cycles, and a tiny render whose clouds show."""
import json
import math

import bpy
import mathutils
import numpy as np
import pytest

pytestmark = pytest.mark.blender

from addon_helpers import addon_module, enable_addon, render_pixels, reset_scene  # noqa: E402

SMALL = dict(coverage=0.15, size_min_m=200.0, size_max_m=700.0, seed=3, voxel_size_auto=False, voxel_size_m=60.0)


@pytest.fixture(scope="module", autouse=True)
def addon():
    return enable_addon()


def _plane(size_x, size_y, location=(0.0, 0.0, 0.0)):
    mesh = bpy.data.meshes.new("Region")
    hx, hy = size_x / 2, size_y / 2
    mesh.from_pydata([(-hx, -hy, 0), (hx, -hy, 0), (hx, hy, 0), (-hx, hy, 0)], [], [(0, 1, 2, 3)])
    obj = bpy.data.objects.new("Region", mesh)
    obj.location = location
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.update()
    return obj


def _camera(scene, location, look_at, lens=35.0):
    data = bpy.data.cameras.new("Camera")
    data.lens, data.sensor_width, data.sensor_fit, data.clip_end = lens, 36.0, "HORIZONTAL", 200000.0
    obj = bpy.data.objects.new("Camera", data)
    eye = mathutils.Vector(location)
    obj.matrix_world = mathutils.Matrix.LocRotScale(eye, (mathutils.Vector(look_at) - eye).to_track_quat("-Z", "Y"),
                                                    None)
    scene.collection.objects.link(obj)
    scene.camera = obj
    return obj


def test_add_cloud_field_uses_the_selected_plane_as_region_and_is_undoable():
    scene = reset_scene()
    plane = _plane(6000.0, 4000.0, (1000.0, -500.0, 0.0))
    bpy.context.view_layer.objects.active = plane
    plane.select_set(True)
    cls = bpy.types.SKYADDON_OT_add_cloud_field
    assert {"REGISTER", "UNDO"} <= set(cls.bl_options) and cls.__doc__
    assert bpy.ops.skyaddon.add_cloud_field() == {"FINISHED"}
    clouds = addon_module("skyaddon.clouds")
    assert clouds.cloud_fields(scene) == [plane]
    spec = clouds.field_spec(plane)
    assert spec.region_size_m == pytest.approx((6000.0, 4000.0))
    assert spec.region_center_m == pytest.approx((1000.0, -500.0))
    # Nothing selected: a new 20 km empty at the 3D cursor.
    plane.select_set(False)
    assert bpy.ops.skyaddon.add_cloud_field() == {"FINISHED"}
    empty = [f for f in clouds.cloud_fields(scene) if f is not plane][0]
    assert empty.type == "EMPTY"
    assert clouds.field_spec(empty).region_size_m == pytest.approx((20000.0, 20000.0))


def test_bad_field_settings_fail_with_the_field_named_and_change_nothing():
    scene = reset_scene()
    plane = _plane(3000.0, 3000.0)
    clouds = addon_module("skyaddon.clouds")
    with pytest.raises(ValueError, match="^types: unknown cloud type"):
        clouds.add_cloud_field(scene, region_object=plane, cloud_type="nimbus")
    assert not plane.skyaddon_field.is_field and plane.skyaddon_field.cloud_type == "cumulus"
    too_big = _plane(60000.0, 1000.0)
    with pytest.raises(ValueError, match="^region_size_m: "):
        clouds.add_cloud_field(scene, region_object=too_big)
    assert clouds.cloud_fields(scene) == []


@pytest.mark.parametrize("settings, size, field", [
    (dict(coverage=1.5), (3000.0, 3000.0), "coverage"),
    (dict(), (0.0, 3000.0), "region_size_m"),
    (dict(size_min_m=900.0, size_max_m=400.0), (3000.0, 3000.0), "size_min_m"),
])
def test_the_three_bad_inputs_get_one_error_naming_the_field(settings, size, field):
    # Coverage 1.5, a region of zero size, min size > max size: through the add-on's function
    # and through the operator, one error that names the setting, and nothing is changed
    # (Blender would have clamped the coverage to 1 silently).
    scene = reset_scene()
    clouds = addon_module("skyaddon.clouds")
    plane = _plane(*size)
    with pytest.raises(ValueError, match=f"^{field}: "):
        clouds.add_cloud_field(scene, region_object=plane, **settings)
    assert not plane.skyaddon_field.is_field and plane.skyaddon_field.coverage == pytest.approx(0.3)
    bpy.context.view_layer.objects.active = plane
    plane.select_set(True)
    # bpy.ops raises an operator's one ERROR report as a RuntimeError in scripts.
    with pytest.raises(RuntimeError) as failure:
        bpy.ops.skyaddon.add_cloud_field(**settings)
    errors = [line for line in str(failure.value).splitlines() if "failed:" in line]
    assert len(errors) == 1 and f"Add Cloud Field failed: {field}: " in errors[0], str(failure.value)
    assert clouds.cloud_fields(scene) == [] and not plane.skyaddon_field.is_field
    assert [o for o in scene.objects if o.type == "EMPTY"] == []


def test_bake_culls_the_view_rebakes_only_what_changed_and_make_editable(tmp_path):
    scene = reset_scene()
    clouds = addon_module("skyaddon.clouds")
    field = clouds.add_cloud_field(scene, region_object=_plane(7000.0, 5000.0), **SMALL)
    # Looking east from the west edge: the clouds behind the camera are left out.
    _camera(scene, (-3500.0, 0.0, 2.0), (0.0, 0.0, 900.0))
    scene.render.resolution_x, scene.render.resolution_y = 160, 100
    assert clouds.field_status(field, scene) == "NOT_BAKED"
    assert bpy.ops.skyaddon.bake_clouds() == {"FINISHED"}
    report = clouds.field_reports(scene)[0]
    generated = len(addon_module("skyaddon.clouds.fields").generated_field(field).clouds)
    assert report["clouds_in_field"] == generated
    assert report["skipped_outside_view"] > 0
    volumes = [o for o in scene.objects if o.get("skyaddon_role") == "field_volume"]
    # Every baked cloud (with voxels) in exactly one Volume object (its own, or a merged grid).
    members = [name for o in volumes for name in o["skyaddon_clouds"].split(",")]
    assert len(members) == len(set(members)) == report["baked"] - report["empty"] > 0
    assert 0 < len(volumes) == report["volumes"] <= len(members)
    assert all(o.data.render.space == "WORLD" and o.data.filepath for o in volumes)
    # Each field volume steps by the quality level's field_step_rate voxels (0: Cycles' own
    # step of one voxel).
    rate = addon_module("skyaddon.quality").load_quality(scene.skyaddon.quality).field_step_rate
    index = json.load(open(field.skyaddon_field.baked_index, encoding="utf-8"))
    voxel_of = {v["clouds"][0]: v["voxel_size_m"] for v in index["volumes"]}
    for obj in volumes:
        expected = rate * voxel_of[obj["skyaddon_clouds"].split(",")[0]] if rate != 1.0 else 0.0
        assert obj.data.render.step_size == pytest.approx(expected, rel=1e-6)
    # Neighbours kept off each other's boundary planes: each Volume moved along x, y and z by
    # its shift (kernels.clouds.separation over the index's boxes, in name order), and Cycles'
    # step cap set for the baked grids.
    entries = {e["name"]: e for e in index["clouds"]}
    ordered = sorted(volumes, key=lambda o: o.name)
    boxes = [entries[o["skyaddon_clouds"].split(",")[0]] for o in ordered]
    shifts = addon_module("kernels.clouds.separation").boundary_shifts(
        [b["bounds_min_m"] for b in boxes], [b["bounds_max_m"] for b in boxes], [b["voxel_size_m"] for b in boxes])
    assert shifts.max() > 0.0, "this field's clouds have neighbours"
    for obj, shift in zip(ordered, shifts):
        expected = np.asarray(mathutils.Matrix.Translation((shift,) * 3))
        assert np.allclose(np.asarray(obj.matrix_world), expected), (obj.name, shift)
    assert scene.cycles.volume_max_steps == scene["skyaddon_volume_max_steps"] < 1024
    assert clouds.field_status(field, scene) == "BAKED"

    # Make Editable: the nearest cloud becomes a metaball holding the same elements.
    target = members[0]
    described = {c.name: c for c in addon_module("skyaddon.clouds.fields").generated_field(field).clouds}[target]
    bpy.context.view_layer.objects.active = field
    assert bpy.ops.skyaddon.make_field_cloud_editable(cloud=target) == {"FINISHED"}
    proxy = [o for o in clouds.cloud_proxies(scene)][0]
    assert len(proxy.data.elements) == len(described.description.elements)
    # Blender keeps metaball coordinates in single precision: equal to a centimetre.
    mine = np.array(sorted(e.center_m for e in clouds.world_elements(proxy)))
    theirs = np.array(sorted(e.center_m for e in described.description.elements))
    np.testing.assert_allclose(mine, theirs, atol=0.01)
    assert target in field.skyaddon_field.editable_clouds
    assert clouds.field_status(field, scene) == "OUT_OF_DATE"

    # Re-bake: every field cloud comes from the cache, the proxy is baked once.
    results = clouds.bake_and_apply_clouds(scene)
    field_results = [r for r in results if r.get("field") == field.name]
    assert len(field_results) == report["baked"] - 1 and all(r["reused_cache"] for r in field_results)
    assert [r for r in results if "field" not in r][0]["cloud"] == proxy.name
    # The field's grids no longer hold the cloud made editable (its proxy has its own).
    assert not any(target in o["skyaddon_clouds"].split(",") for o in scene.objects
                   if o.get("skyaddon_role") == "field_volume")

    # Change a setting: out of date; the re-bake replaces the volumes, none left stale.
    field.skyaddon_field.seed = 4
    assert clouds.field_status(field, scene) == "OUT_OF_DATE"
    clouds.bake_and_apply_clouds(scene)
    volumes = [o for o in scene.objects if o.get("skyaddon_role") == "field_volume"]
    members = [name for o in volumes for name in o["skyaddon_clouds"].split(",")]
    report = clouds.field_reports(scene)[0]
    assert len(members) == len(set(members)) == report["baked"] + report["reused"] - report["empty"]
    assert len(volumes) == report["volumes"]


def test_the_bake_plan_is_computed_once_per_content(monkeypatch):
    # The panel shows each field's status at every redraw: the plan behind it is cached by
    # what it is made from, and made again when that changes (here the camera).
    scene = reset_scene()
    clouds = addon_module("skyaddon.clouds")
    fields = addon_module("skyaddon.clouds.fields")
    field = clouds.add_cloud_field(scene, region_object=_plane(7000.0, 5000.0), **SMALL)
    camera = _camera(scene, (-3500.0, 0.0, 2.0), (0.0, 0.0, 900.0))
    scene.render.resolution_x, scene.render.resolution_y = 160, 100
    made = []
    original = fields.field_bake.plan_field_bake
    monkeypatch.setattr(fields.field_bake, "plan_field_bake", lambda *a, **k: made.append(1) or original(*a, **k))
    generated = fields.generated_field(field)
    first = fields._plan(field, scene, generated)
    assert fields._plan(field, scene, generated) is first and len(made) == 1
    camera.location.x += 500.0
    bpy.context.view_layer.update()
    assert fields._plan(field, scene, generated) is not first and len(made) == 2


def test_cirrus_renders_with_the_ice_phase_whatever_the_scene_phase():
    scene = reset_scene()
    clouds = addon_module("skyaddon.clouds")
    scene.skyaddon.cloud_phase = "MIE"
    clouds.add_cloud_field(scene, region_object=_plane(16000.0, 16000.0), cloud_type="cirrus", coverage=0.2,
                           seed=2, voxel_size_auto=False, voxel_size_m=200.0)
    clouds.bake_and_apply_clouds(scene)
    volumes = [o for o in scene.objects if o.get("skyaddon_role") == "field_volume"]
    assert volumes
    for obj in volumes:
        tree = obj.active_material.node_tree
        assert not any(n.bl_idname == "ShaderNodeVolumeScatter" for n in tree.nodes)
        principled = [n for n in tree.nodes if n.bl_idname == "ShaderNodeVolumePrincipled"]
        assert principled and principled[0].inputs["Anisotropy"].default_value == pytest.approx(0.75)


def test_a_field_shows_in_a_tiny_render(tmp_path):
    scene = reset_scene()
    clouds = addon_module("skyaddon.clouds")
    clouds.add_cloud_field(scene, region_object=_plane(8000.0, 8000.0, (0.0, 5000.0, 0.0)),
                                   coverage=0.3, size_min_m=300.0, size_max_m=900.0, seed=1)
    _camera(scene, (0.0, 0.0, 2.0), (0.0, 5000.0, 1700.0), lens=20.0)
    scene.render.resolution_x, scene.render.resolution_y = 64, 40
    world = bpy.data.worlds.new("blue")
    world.color = (0.05, 0.1, 0.3)
    scene.world = world
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.data.energy = 4.0
    sun.rotation_euler = (math.radians(40.0), 0.0, math.radians(160.0))
    scene.collection.objects.link(sun)
    clouds.bake_and_apply_clouds(scene)
    scene.render.engine = "CYCLES"
    scene.cycles.samples, scene.cycles.volume_bounces, scene.cycles.use_denoising = 4, 4, False
    scene.cycles.device = "CPU"
    # The preview level's integrator: biased ray marching.  (Cycles 5.0's null scattering took
    # 10 minutes on these 60 small volumes at 64×40; docs/BENCHMARKS.md, "Cloud fields".)
    scene.cycles.volume_biased = True
    with_clouds = render_pixels(scene, tmp_path)
    for obj in scene.objects:
        if obj.get("skyaddon_role") == "field_volume":
            obj.hide_render = True
    clear = render_pixels(scene, tmp_path)
    # The clouds (white, sunlit) raise the red channel over the blue sky where they are.
    changed = np.abs(with_clouds - clear).max(axis=-1) > 0.02
    assert 0.05 < changed.mean() < 0.9, changed.mean()
    assert (with_clouds[..., 0][changed] > clear[..., 0][changed]).mean() > 0.6


def test_a_far_field_is_hazed_by_aerial_perspective_through_shared_slices(tmp_path):
    # A field 14-26 km away in the card scene's view: aerial perspective gives every field
    # cloud the slice of its 5° azimuth bin and a material per (medium, slice); the render's
    # cloud pixels lose contrast against the sky; switched off, the plain materials come back
    # and the hazed ones are removed.
    from addon_helpers import cloud_pixels, read_render_result
    from aerial_cards import CAMERA, VIEW_AZIMUTH, card_scene, direction
    enable_addon()
    scene, _grey, cards = card_scene(10.0, 96, 60, 8)
    for _distance, card in cards:
        bpy.data.objects.remove(card)
    clouds = addon_module("skyaddon.clouds")
    centre = CAMERA + 20000.0 * direction(VIEW_AZIMUTH)
    clouds.add_cloud_field(scene, region_object=_plane(12000.0, 12000.0, (centre[0], centre[1], 0.0)),
                           coverage=0.3, size_min_m=400.0, size_max_m=1200.0, seed=5, voxel_size_auto=False,
                           voxel_size_m=80.0)
    clouds.bake_and_apply_clouds(scene)
    volumes = [o for o in scene.objects if o.get("skyaddon_role") == "field_volume"]
    assert len(volumes) >= 2
    scene.cycles.volume_bounces, scene.cycles.samples = 4, 8
    bpy.ops.render.render(write_still=False, scene=scene.name)
    off = read_render_result(scene, str(tmp_path / "off.exr"))
    aerial = addon_module("skyaddon.aerial.scene")
    decision = aerial.apply_aerial_perspective(scene, "ON")
    assert decision["enabled"] and decision["clouds_hazed"] == len(volumes)
    slices = {o["skyaddon_aerial_slice"] for o in volumes}
    assert 1 <= len(slices) <= 12          # the view is about 40° wide: 5° bins
    pairs = {(o["skyaddon_medium"], o["skyaddon_aerial_slice"]) for o in volumes}
    materials = {o.active_material.name for o in volumes}
    assert len(materials) == len(pairs)
    assert all(any(n.name == "Aerial Perspective (camera rays)" for n in bpy.data.materials[m].node_tree.nodes)
               for m in materials)
    bpy.ops.render.render(write_still=False, scene=scene.name)
    on = read_render_result(scene, str(tmp_path / "on.exr"))
    clear, weights, cloud = cloud_pixels(scene, volumes, off, tmp_path)
    assert cloud.sum() > 20
    # Seen through 14-26 km of air, the clouds lose contrast against the sky behind them
    # (measured with multiple scattering: 0.43 of it).  The contrast is the mean |cloud - sky|
    # per pixel: the spread of the cloud pixels alone also holds the in-scattered light's own
    # change from 14 to 26 km, which the haze adds.
    luminance = lambda image: image @ weights
    contrast = lambda image: np.abs(luminance(image[cloud]) - luminance(clear[cloud])).mean()
    assert contrast(on) < 0.7 * contrast(off)
    aerial.apply_aerial_perspective(scene, "OFF")
    assert all("skyaddon_aerial_slice" not in o for o in volumes)
    plain = {o.active_material.name for o in volumes}
    assert len(plain) == len({o["skyaddon_medium"] for o in volumes})
    assert not any(n.name == "Aerial Perspective (camera rays)"
                   for m in plain for n in bpy.data.materials[m].node_tree.nodes)
    assert not any(m.get("skyaddon_slice") for m in bpy.data.materials)
