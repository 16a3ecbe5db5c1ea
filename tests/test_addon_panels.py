"""Every panel's draw() against a recording layout: each property and operator it names
exists, every icon is a real Blender icon, and every branch of the panels is drawn.

``wm.call_panel`` crashes in background mode, so draw() runs with a stand-in ``layout``
that records calls and checks them against Blender's RNA as it goes.
"""
import math
import types

import bpy
import pytest

pytestmark = pytest.mark.blender

from addon_helpers import addon_module, enable_addon, reset_scene  # noqa: E402

_ICONS = set(bpy.types.UILayout.bl_rna.functions["label"].parameters["icon"].enum_items.keys())


class RecordedOperator:
    """What ``layout.operator`` returns: setting an attribute must name a real property."""

    def __init__(self, idname, rna):
        object.__setattr__(self, "_idname", idname)
        object.__setattr__(self, "_rna", rna)

    def __setattr__(self, name, value):
        assert name in self._rna.properties, f"{self._idname} has no property {name!r}"


class RecordingLayout:
    """Minimal UILayout stand-in; unknown layout calls fail the test loudly."""

    _FLAGS = {"use_property_split", "use_property_decorate", "enabled", "active", "alert",
              "scale_x", "scale_y", "alignment"}

    def __init__(self, record):
        object.__setattr__(self, "record", record)

    def __setattr__(self, name, value):
        assert name in self._FLAGS, f"layout.{name} is not a UILayout attribute used here"

    def _child(self, **_kw):
        return RecordingLayout(self.record)

    row = column = box = split = column_flow = grid_flow = _child

    def separator(self, **_kw):
        pass

    def _check_icon(self, icon):
        if icon is not None:
            assert icon in _ICONS, f"unknown icon {icon!r}"

    def label(self, *, text="", icon=None, **_kw):
        self._check_icon(icon)
        self.record["labels"].append(text)

    def prop(self, data, property, *, text=None, icon=None, **_kw):
        self._check_icon(icon)
        assert data is not None, f"prop({property!r}) on None"
        assert property in data.bl_rna.properties, \
            f"{data.bl_rna.identifier} has no property {property!r}"
        self.record["props"].append((data.bl_rna.identifier, property))

    def operator(self, idname, *, text=None, icon=None, **_kw):
        self._check_icon(icon)
        module, _, name = idname.partition(".")
        assert name and hasattr(getattr(bpy.ops, module), name), f"no operator {idname!r}"
        rna = getattr(getattr(bpy.ops, module), name).get_rna_type()
        self.record["operators"].append(idname)
        return RecordedOperator(idname, rna)

    def __getattr__(self, name):
        raise AssertionError(f"the recording layout does not model layout.{name}(); "
                             "extend the test if the panel needs it")


def _panels():
    panels = addon_module("skyaddon.panels")
    return panels, panels.CLASSES


def _draw_all(context):
    _, classes = _panels()
    records = {}
    for cls in classes:
        assert cls.poll(context)
        record = {"labels": [], "props": [], "operators": []}
        cls.draw(types.SimpleNamespace(layout=RecordingLayout(record)), context)
        records[cls.bl_idname] = record
    return records


@pytest.fixture()
def scene():
    enable_addon()
    return reset_scene()


def test_panels_live_in_the_sky_tab_and_world_properties():
    enable_addon()
    _, classes = _panels()
    view3d = [c for c in classes if c.bl_space_type == "VIEW_3D"]
    world = [c for c in classes if c.bl_space_type == "PROPERTIES"]
    assert len(view3d) == len(world) == 4
    assert all(c.bl_region_type == "UI" and c.bl_category == "Sky" for c in view3d)
    assert all(c.bl_region_type == "WINDOW" and c.bl_context == "world" for c in world)
    for cls in classes:
        assert cls.is_registered


def test_default_state_names_only_real_properties_and_operators(scene):
    records = _draw_all(bpy.context)
    operators = {op for r in records.values() for op in r["operators"]}
    assert operators == {"skyaddon.bake_sky", "skyaddon.add_cloud", "skyaddon.add_cloud_field",
                         "skyaddon.bake_clouds", "skyaddon.setup_render"}
    props = {p for r in records.values() for _, p in r["props"]}
    for name in ("sky_model", "atmosphere_preset", "air_density", "aerosol_density",
                 "ozone_density", "ground_albedo", "altitude_m", "sun_elevation_deg",
                 "sun_azimuth_deg", "quality", "cloud_preset", "cloud_base_m"):
        assert name in props
    labels = [label for r in records.values() for label in r["labels"]]
    assert "Not baked" in labels


def test_every_branch_draws(scene):
    settings = scene.skyaddon
    # Preetham, explicit texture, sun from a lamp.
    settings.sky_model = "PREETHAM"
    settings.texture_size = "EXPLICIT"
    settings.sun_source = "LAMP"
    lamp = bpy.data.objects.new("User Sun", bpy.data.lights.new("User Sun", "SUN"))
    scene.collection.objects.link(lamp)
    # Tilted 60° from the zenith toward -Y, i.e. the sun 30° up in the south.
    lamp.rotation_euler = (math.radians(60.0), 0.0, 0.0)
    bpy.context.view_layer.update()
    settings.sun_lamp = lamp
    # A cloud proxy and a Sky Sun (as a bake would leave them).
    mball = bpy.data.metaballs.new("Cloud")
    mball.elements.new(type="BALL")
    proxy = bpy.data.objects.new("Cloud", mball)
    proxy.skyaddon_cloud.is_cloud = True
    scene.collection.objects.link(proxy)
    sun = bpy.data.objects.new("Sky Sun", bpy.data.lights.new("Sky Sun", "SUN"))
    sun["skyaddon_role"] = "sky_sun"
    scene.collection.objects.link(sun)
    settings.sky_baked_hash = "0123456789abcdef"
    settings.sky_baked_path = "/nonexistent/sky.exr"

    records = _draw_all(bpy.context)
    props = {p for r in records.values() for p in r["props"]}
    assert ("SkyAddonSceneSettings", "turbidity") in props
    assert ("SkyAddonSceneSettings", "texture_width") in props
    assert ("SkyAddonSceneSettings", "sun_lamp") in props
    assert ("SunLight", "color") in props and ("SunLight", "angle") in props
    for name in ("preset", "seed", "voxel_size_m", "density_scale"):
        assert ("SkyAddonCloudSettings", name) in props
    labels = [label for r in records.values() for label in r["labels"]]
    assert "Missing file" in labels          # the recorded sky file does not exist
    # The lamp's direction is shown in the kernel's convention (azimuth 180° = south).
    assert "Elevation 30.0°, azimuth 180.0°" in labels
    assert "Cloud" in labels and "Not baked" in labels


def test_render_quality_shows_the_measured_cost_and_the_scene_needs(scene):
    """The Render Quality section states each level's measured time and error (the
    preset's [expected] table); the Sky section shows the auto texture, the sky tolerance
    and the measured settings it picks; an auto-voxel cloud shows its voxel size."""
    quality = addon_module("skyaddon.quality")
    settings = scene.skyaddon
    data = bpy.data.cameras.new("Camera")
    camera = bpy.data.objects.new("Camera", data)
    scene.collection.objects.link(camera)
    scene.camera = camera
    settings.sky_tolerance = 0.1
    settings.cloud_voxel_size_auto = True
    addon_module("skyaddon.clouds").add_cloud(scene, location_m=(0.0, 3000.0, 500.0), size_m=400.0)
    for level in ("preview", "final", "reference"):
        settings.quality = level
        preset = quality.load_quality(level)
        records = _draw_all(bpy.context)
        labels = [label for r in records.values() for label in r["labels"]]
        assert (f"Measured: about {preset.expected_render_time_s:.0f} s on 2 CPU cores, "
                f"RMS error {100 * preset.expected_rms_error:.1f} % of display white") in labels
        props = {p for r in records.values() for p in r["props"]}
        assert ("SkyAddonSceneSettings", "sky_tolerance") in props
        assert ("SkyAddonCloudSettings", "voxel_size_auto") in props
        assert ("SkyAddonCloudSettings", "voxel_size_m") not in props    # auto: shown as a label
        assert any(label.startswith("Texture ") and "(camera and resolution)" in label for label in labels)
        assert any("wavelengths" in label and "measured error" in label for label in labels)
        assert any(label.startswith("Voxel ") and label.endswith("m (about one pixel)") for label in labels)


def test_aerial_perspective_is_in_the_panel_with_its_tolerance_and_state(scene):
    """Auto | On | Off in the Render Quality section; the tolerance only for Auto; the last
    decision (Setup Render) as a label."""
    settings = scene.skyaddon
    drawn = {}
    for mode in ("AUTO", "ON", "OFF"):
        settings.aerial_perspective = mode
        records = _draw_all(bpy.context)
        drawn[mode] = {p for r in records.values() for _, p in r["props"]}
    assert all("aerial_perspective" in props for props in drawn.values())
    assert "aerial_tolerance" in drawn["AUTO"]
    assert "aerial_tolerance" not in drawn["ON"] and "aerial_tolerance" not in drawn["OFF"]
    settings.aerial_perspective = "AUTO"
    assert bpy.ops.skyaddon.setup_render() == {"FINISHED"}
    labels = [label for r in _draw_all(bpy.context).values() for label in r["labels"]]
    assert "Off: the scene has no camera" in labels, labels
