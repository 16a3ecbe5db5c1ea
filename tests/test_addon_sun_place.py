"""The Sun section's Place and Time and From Sun Position modes, and the sky that follows the frame.

* Place and Time gives the NREL SPA sun of the place, the local date and time in its IANA
  zone (daylight saving included), turned by the north offset; a place preset fills the
  coordinates and the zone; Seconds per Frame advances the time with the frame;
* From Sun Position reads Blender's Sun Position extension's own settings (``sun_position``
  is not in bpy 5.0.1's addons_core, it is an extension now, so a stand-in registers the
  same ``scene.sun_pos_properties``);
* a frame change re-gives the sky: the sun lamp and the world's rotation follow each frame.
"""
import datetime
import math
import os
import zoneinfo

import bpy
import numpy as np
import pytest

from addon_helpers import addon_module, enable_addon, reset_scene
import kernels
from kernels import sky as sky_kernel

pytestmark = pytest.mark.blender


@pytest.fixture()
def scene():
    enable_addon()
    return reset_scene()


def _vector(elevation, azimuth):
    return sky_kernel.sun_direction(elevation, azimuth)


def test_place_and_time_is_the_spa_sun_of_that_local_time(scene):
    sky = addon_module("skyaddon.sky")
    sun_place = addon_module("skyaddon.sun_place")
    settings = scene.skyaddon
    settings.sun_source = "PLACE_TIME"
    settings.location_preset = "new-york"
    assert (settings.latitude_deg, settings.longitude_deg, settings.time_zone) == \
        (pytest.approx(40.7128), pytest.approx(-74.006), "America/New_York")
    settings.date_year, settings.date_month, settings.date_day = 2026, 6, 21
    settings.time_of_day_h = 20.0
    when = datetime.datetime(2026, 6, 21, 20, 0, tzinfo=zoneinfo.ZoneInfo("America/New_York"))
    elevation, azimuth = kernels.sun_position(40.7128, -74.006, when, altitude_m=settings.altitude_m)
    assert np.allclose(sky.sun_direction_for(scene), _vector(elevation, azimuth), atol=1e-6)
    assert sun_place.local_datetime(scene).utcoffset() == datetime.timedelta(hours=-4)   # EDT
    settings.north_offset_deg = 15.0
    assert sun_place.place_time_sun(scene)[1] == pytest.approx((azimuth + 15.0) % 360.0, abs=1e-4)
    settings.date_month, settings.date_day = 1, 15
    assert sun_place.local_datetime(scene).utcoffset() == datetime.timedelta(hours=-5)   # EST
    # Seconds per Frame: frame 11 of a scene starting at 1 is 600 s later.
    settings.time_step_s = 60.0
    scene.frame_start = 1
    assert (sun_place.local_datetime(scene, 11) - sun_place.local_datetime(scene, 1)).total_seconds() == 600.0


@pytest.mark.parametrize("change,message", [
    ({"time_zone": "Mars/Olympus_Mons"}, "time_zone: unknown time zone 'Mars/Olympus_Mons'"),
    ({"date_month": 2, "date_day": 30}, "date_day: 2026-02-30 is not a date"),
    ({"date_month": 3, "date_day": 8, "time_of_day_h": 2.5}, "time_of_day_h: 2026-03-08T02:30:00 does not exist"),
])
def test_bad_place_and_time_names_the_setting(scene, change, message):
    sky = addon_module("skyaddon.sky")
    settings = scene.skyaddon
    settings.sun_source = "PLACE_TIME"
    settings.time_zone = "America/New_York"
    settings.date_year, settings.date_month, settings.date_day = 2026, 6, 21
    for key, value in change.items():
        setattr(settings, key, value)
    with pytest.raises(ValueError, match=message):
        sky.sun_direction_for(scene)


class StandInSunPosition(bpy.types.PropertyGroup):
    """The settings of Blender's Sun Position extension that its sun depends on (same names)."""
    latitude: bpy.props.FloatProperty()
    longitude: bpy.props.FloatProperty()
    year: bpy.props.IntProperty(default=2026)
    month: bpy.props.IntProperty(default=1)
    day: bpy.props.IntProperty(default=1)
    use_day_of_year: bpy.props.BoolProperty(default=False)
    day_of_year: bpy.props.IntProperty(default=1)
    time: bpy.props.FloatProperty(default=12.0)
    UTC_zone: bpy.props.FloatProperty(default=0.0)
    use_daylight_savings: bpy.props.BoolProperty(default=False)
    north_offset: bpy.props.FloatProperty(default=0.0)
    use_refraction: bpy.props.BoolProperty(default=True)


def test_from_sun_position_reads_the_extensions_settings(scene):
    import addon_utils
    # bpy 5.0.1 ships no sun_position add-on: it is an extension on extensions.blender.org.
    assert "sun_position" not in {module.__name__ for module in addon_utils.modules()}
    sky = addon_module("skyaddon.sky")
    settings = scene.skyaddon
    settings.sun_source = "SUN_POSITION"
    with pytest.raises(ValueError, match="sun_source: 'From Sun Position' needs Blender's Sun Position"):
        sky.sun_direction_for(scene)
    bpy.utils.register_class(StandInSunPosition)
    bpy.types.Scene.sun_pos_properties = bpy.props.PointerProperty(type=StandInSunPosition)
    try:
        props = scene.sun_pos_properties
        props.latitude, props.longitude = 51.5074, -0.1278
        props.year, props.month, props.day, props.time = 2026, 6, 21, 21.0
        props.UTC_zone, props.use_daylight_savings = 0.0, True        # BST: 20:00 UTC
        props.north_offset = math.radians(10.0)
        utc = datetime.datetime(2026, 6, 21, 20, 0, tzinfo=datetime.timezone.utc)
        elevation, azimuth = kernels.sun_position(51.5074, -0.1278, utc, altitude_m=settings.altitude_m)
        assert np.allclose(sky.sun_direction_for(scene), _vector(elevation, azimuth + 10.0), atol=1e-6)
        props.use_refraction = False
        geometric, _ = kernels.sun_position(51.5074, -0.1278, utc, altitude_m=settings.altitude_m, pressure_hpa=0.0)
        assert sky_kernel.sun_angles_deg(sky.sun_direction_for(scene))[0] == pytest.approx(geometric, abs=1e-6)
    finally:
        del bpy.types.Scene.sun_pos_properties
        bpy.utils.unregister_class(StandInSunPosition)


def test_the_panel_draws_both_modes(scene):
    from test_addon_panels import _draw_all
    settings = scene.skyaddon
    settings.sun_source = "PLACE_TIME"
    settings.location_preset = "tromso"
    settings.date_year, settings.date_month, settings.date_day, settings.time_of_day_h = 2026, 12, 21, 0.0
    settings.time_step_s = 30.0
    records = _draw_all(bpy.context)
    props = {p for r in records.values() for p in r["props"]}
    for name in ("location_preset", "latitude_deg", "longitude_deg", "date_year", "time_of_day_h", "time_zone",
                 "north_offset_deg", "time_step_s", "animate_sky"):
        assert ("SkyAddonSceneSettings", name) in props
    labels = [label for r in records.values() for label in r["labels"]]
    assert any(label.startswith("2026-12-21 00:00:00 CET: elevation -") for label in labels), labels
    settings.sun_source = "SUN_POSITION"
    labels = [label for r in _draw_all(bpy.context).values() for label in r["labels"]]
    assert "Sun Position extension not enabled" in labels


def test_the_sky_follows_the_frame(scene):
    sky = addon_module("skyaddon.sky")
    sun_place = addon_module("skyaddon.sun_place")
    settings = scene.skyaddon
    settings.sun_source = "PLACE_TIME"
    settings.location_preset = "new-york"
    settings.date_year, settings.date_month, settings.date_day, settings.time_of_day_h = 2026, 6, 21, 12.0
    settings.time_step_s = 480.0
    settings.texture_size = "EXPLICIT"
    settings.texture_width = 64
    settings.sky_tolerance = 0.1            # above the measured floor of a whole sky (TRADEOFFS.md)
    scene.frame_start, scene.frame_end = 1, 3
    settings.animate_sky = True
    for frame in (1, 2, 3):
        scene.frame_set(frame)              # the frame-change handler gives the sky
        elevation, azimuth = sun_place.place_time_sun(scene, frame)
        lamp = sky.find_sky_sun()
        axis = lamp.matrix_world.to_3x3() @ __import__("mathutils").Vector((0.0, 0.0, 1.0))
        assert np.allclose(tuple(axis), _vector(elevation, azimuth), atol=1e-5)
        mapping = scene.world.node_tree.nodes["Sky Rotation"]
        assert mapping.inputs["Rotation"].default_value[2] == pytest.approx(math.radians(azimuth), abs=1e-5)
    summary = sky.time_lapse_sky(scene).summary()
    assert summary["frames"] == 3 and summary["sky_bakes"] <= 3
    assert os.path.isfile(scene.world.node_tree.nodes["Sky Texture"].image.filepath_from_user())


def test_a_night_frame_bakes_nothing_and_shows_a_black_sky(scene):
    sky = addon_module("skyaddon.sky")
    settings = scene.skyaddon
    settings.sun_source = "PLACE_TIME"
    settings.location_preset = "tromso"                 # polar night: the Sun near −44° at midnight
    settings.date_year, settings.date_month, settings.date_day, settings.time_of_day_h = 2026, 12, 21, 0.0
    settings.time_step_s = 60.0
    settings.texture_size = "EXPLICIT"
    settings.texture_width = 64
    scene.frame_start, scene.frame_end = 1, 2
    settings.animate_sky = True
    scene.frame_set(1)
    entry = sky.frame_sky(scene)
    assert entry["kind"] == "night" and entry["bakes"] == [] and entry["night"] is True
    nodes = scene.world.node_tree.nodes
    assert "Sky Texture" not in nodes
    assert tuple(nodes["Sky Background"].inputs["Color"].default_value)[:3] == (0.0, 0.0, 0.0)
    summary = sky.time_lapse_sky(scene).summary()
    assert summary["night"] == 2 and summary["sky_bakes"] == 0
