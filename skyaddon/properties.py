"""The add-on's settings, saved in the .blend: ``scene.skyaddon``, ``object.skyaddon_cloud``
and ``object.skyaddon_field``.

Everything the bakes read lives here, so a saved file re-bakes to the same result.
Units are in the names (``_m`` metres, ``_deg`` degrees, ``_um`` micrometres).  Preset
names are strings (with a search list) rather than enums: an enum is stored as an index
and would silently change meaning when presets are added or renamed.
"""
import bpy
from bpy.props import (BoolProperty, EnumProperty, FloatProperty, IntProperty,
                       PointerProperty, StringProperty)

from . import quality, ranges

SKY_MODELS = [
    ("PHYSICAL", "Physical (spectral)",
     "Spectral single + multiple scattering through a layered atmosphere (Bruneton 2017)"),
    ("PREETHAM", "Preetham",
     "Analytic daylight model of Preetham et al. 1999 (turbidity only)"),
]

SUN_SOURCES = [
    ("MANUAL", "Elevation / Azimuth", "Sun direction from the elevation and azimuth below"),
    ("LAMP", "Sun Lamp", "Sun direction follows the rotation of a chosen sun lamp"),
    ("PLACE_TIME", "Place and Time",
     "The Sun seen from a place at a local date and time (NREL's Solar Position Algorithm); "
     "the time may be keyframed or advance with the frame"),
    ("SUN_POSITION", "From Sun Position",
     "Read the place and time of Blender's Sun Position extension (it must be enabled)"),
]


def _location_names(_self, _context, edit_text):
    from ..kernels import sun_time
    return [name for name in sun_time.list_locations() if edit_text.lower() in name.lower()]


def _apply_location(self, _context):
    """Fill latitude, longitude, altitude and zone when a place is picked (unknown: left as is)."""
    if not self.location_preset:
        return
    from . import sun_place
    try:
        sun_place.apply_location_preset(self, self.location_preset)
    except ValueError:
        pass     # the panel shows the name; Bake Sky reports what is wrong with it



def _quality_levels():
    """Enum items of the quality levels of presets/quality (``quality.list_quality``), cheapest
    first; each item's number is its place in that order (what a .blend stores)."""
    presets = sorted((quality.load_quality(name) for name in quality.list_quality()),
                     key=lambda preset: (preset.expected_render_time_s, preset.name))
    return [(p.name, p.name.replace("-", " ").title(), p.description, index) for index, p in enumerate(presets)]


QUALITY_LEVELS = _quality_levels()
DEFAULT_QUALITY = "preview"

TEXTURE_SIZES = [
    ("AUTO", "Auto", "Sky texture whose texels are no larger than one camera pixel "
     "(camera field of view and render resolution), at most the quality level's width"),
    ("EXPLICIT", "Explicit", "Sky texture width given below (height is half the width)"),
]

AERIAL_PERSPECTIVE_MODES = [
    ("AUTO", "Auto", "On when the farthest visible geometry is hazed by more than the tolerance "
     "(its transmittance is below 1 - tolerance); off for a scene a few hundred metres deep"),
    ("ON", "On", "Always: the air between the camera and everything in the scene"),
    ("OFF", "Off", "Never: the sky is a backdrop, the air in front of the scene is empty"),
]

CLOUD_PHASES = [
    ("MIE", "Mie (droplets)",
     "Cycles' Mie phase fit for water droplets of the given diameter (Volume Scatter)"),
    ("HG", "Henyey-Greenstein",
     "Principled Volume with a Henyey-Greenstein lobe of anisotropy g"),
]

ROLE_KEY = "skyaddon_role"
"""Custom property that marks the data-blocks the add-on owns (by role, never by name, so a
user's own "Sky World" or "Clouds" is never touched)."""

DEFAULT_ATMOSPHERE = "earth-clear"
DEFAULT_CLOUD_PRESET = "cumulus-humilis"


def _atmosphere_names(_self, _context, edit_text):
    from ..kernels import atmosphere
    return [name for name in atmosphere.list_presets() if edit_text.lower() in name.lower()]


def _cloud_preset_names(_self, _context, edit_text):
    from ..kernels import clouds
    return [name for name in clouds.list_cloud_presets() if edit_text.lower() in name.lower()]


def _is_sun_lamp(_self, obj):
    return obj.type == "LIGHT" and obj.data.type == "SUN"


class SkyAddonSceneSettings(bpy.types.PropertyGroup):
    """Sky, sun, quality and cloud defaults of one scene (``scene.skyaddon``)."""

    # --- sky -------------------------------------------------------------------------
    sky_model: EnumProperty(name="Sky Model", items=SKY_MODELS, default="PHYSICAL")
    atmosphere_preset: StringProperty(
        name="Atmosphere", default=DEFAULT_ATMOSPHERE, search=_atmosphere_names,
        description="Atmosphere preset of the physical model (presets/atmosphere/*.toml)")
    air_density: FloatProperty(
        name="Air", default=1.0, min=0.0, max=1000.0, soft_max=10.0,
        description="Multiplier of the air (Rayleigh) number density")
    aerosol_density: FloatProperty(
        name="Aerosols", default=1.0, min=0.0, max=1000.0, soft_max=10.0,
        description="Multiplier of the aerosol (Mie) number density; haze")
    ozone_density: FloatProperty(
        name="Ozone", default=1.0, min=0.0, max=1000.0, soft_max=10.0,
        description="Multiplier of the ozone number density (blue of twilight)")
    turbidity: FloatProperty(
        name="Turbidity", default=3.0, min=1.7, max=10.0,
        description="Preetham turbidity: 2 = very clear, 10 = hazy (the model's fitted range)")
    ground_albedo: FloatProperty(
        name="Ground Albedo", default=0.3, min=0.0, max=1.0, subtype="FACTOR",
        description="Lambertian albedo of the ground under the atmosphere")
    altitude_m: FloatProperty(
        name="Observer Altitude", default=0.0, min=0.0, max=100000.0, soft_max=20000.0,
        unit="LENGTH", description="Height of the camera above sea level in metres")

    # --- sun -------------------------------------------------------------------------
    sun_source: EnumProperty(name="Sun From", items=SUN_SOURCES, default="MANUAL")
    sun_elevation_deg: FloatProperty(
        name="Elevation", default=ranges.DEFAULT_SUN_ELEVATION_DEG, min=ranges.SUN_ELEVATION_DEG[0],
        max=ranges.SUN_ELEVATION_DEG[1],
        description="Angle of the sun's centre above the horizon in degrees (below 0: twilight "
                    "and night, the sun lamp then gets no light)")
    sun_azimuth_deg: FloatProperty(
        name="Azimuth", default=ranges.DEFAULT_SUN_AZIMUTH_DEG, min=ranges.SUN_AZIMUTH_DEG[0],
        max=ranges.SUN_AZIMUTH_DEG[1],
        description="Compass direction of the sun in degrees, clockwise from north "
                    "(+Y is north, +X east, as Blender's Sun Position add-on); 270 = west")
    sun_lamp: PointerProperty(
        name="Sun Lamp", type=bpy.types.Object, poll=_is_sun_lamp,
        description="Sun lamp whose rotation gives the sun direction (its -Z axis points "
                    "away from the sun)")
    # Place and time (sun_source PLACE_TIME; skyaddon.sun_place)
    location_preset: StringProperty(
        name="Place", default="", search=_location_names, update=_apply_location,
        description="A named place of presets/locations: sets latitude, longitude, altitude and time zone")
    latitude_deg: FloatProperty(name="Latitude", default=40.7128, min=-90.0, max=90.0, precision=4,
                                description="Degrees north (negative: south)")
    longitude_deg: FloatProperty(name="Longitude", default=-74.006, min=-180.0, max=180.0, precision=4,
                                 description="Degrees east (negative: west)")
    date_year: IntProperty(name="Year", default=2026, min=1, max=6000)
    date_month: IntProperty(name="Month", default=6, min=1, max=12)
    date_day: IntProperty(name="Day", default=21, min=1, max=31)
    time_of_day_h: FloatProperty(
        name="Time of Day", default=20.0, min=0.0, max=24.0, precision=4,
        description="Local clock time in hours (20.5 = 20:30) in the time zone below; keyframe it to "
                    "animate the sun")
    time_zone: StringProperty(
        name="Time Zone", default="America/New_York",
        description="IANA time zone of the local time (America/New_York, Europe/Berlin, UTC); "
                    "daylight saving time follows the zone's rules")
    north_offset_deg: FloatProperty(
        name="North Offset", default=0.0, min=-360.0, max=360.0,
        description="Scene azimuth of true north, clockwise from +Y (as the Sun Position add-on)")
    time_step_s: FloatProperty(
        name="Seconds per Frame", default=0.0, min=0.0, max=86400.0,
        description="Time-lapse: each frame after the scene's first advances the time by this much "
                    "(0: the Time of Day alone, keyframable)")
    animate_sky: BoolProperty(
        name="Sky Follows the Frame", default=False,
        description="On every frame change (viewport playback, animation renders) give the sky the "
                    "frame's sun: baked where the sun moved enough to change it beyond the sky "
                    "tolerance, reused or interpolated otherwise")

    # --- baking / quality ------------------------------------------------------------
    quality: EnumProperty(name="Quality", items=QUALITY_LEVELS, default=DEFAULT_QUALITY)
    texture_size: EnumProperty(name="Texture Size", items=TEXTURE_SIZES, default="AUTO")
    texture_width: IntProperty(
        name="Width", default=1024, min=ranges.SKY_TEXTURE_WIDTH_PX[0], max=ranges.SKY_TEXTURE_WIDTH_PX[1],
        description="Width of the equirectangular sky texture in pixels (height = width/2)")
    sky_tolerance: FloatProperty(
        name="Sky Tolerance", default=0.0, min=ranges.SKY_TOLERANCE[0], max=ranges.SKY_TOLERANCE[1],
        soft_max=0.2, precision=3,
        description="Allowed relative sky error (0.01 = 1 %): the cheapest measured sky "
                    "settings within it are baked (wavelengths, steps, table), and species "
                    "whose effect is below it are left out. 0 = the kernel's converged defaults")
    aerial_perspective: EnumProperty(
        name="Aerial Perspective", items=AERIAL_PERSPECTIVE_MODES, default="AUTO",
        description="Haze: the same atmosphere as the sky between the camera and the scene "
                    "(surfaces through the compositor, the add-on's clouds in their own material; "
                    "no material of yours is edited)")
    aerial_tolerance: FloatProperty(
        name="Haze Tolerance", default=ranges.DEFAULT_AERIAL_TOLERANCE, min=ranges.AERIAL_TOLERANCE[0],
        max=ranges.AERIAL_TOLERANCE[1], soft_max=0.2, precision=3, subtype="FACTOR",
        description="Auto turns aerial perspective on when the farthest visible geometry loses more "
                    "than this fraction of its light to the air (0.05 = 5 %)")
    aerial_state: StringProperty(name="Aerial Perspective State", default="", options={"HIDDEN"},
                                 description="What the last Setup Render decided, and why")
    emissive_preview: BoolProperty(
        name="Emissive Clouds (fast preview)", default=False,
        description="A self-lit approximation: clouds glow by themselves instead of "
                    "being lit by many volume bounces. Fast, not physical")

    # --- cloud defaults --------------------------------------------------------------
    cloud_preset: StringProperty(
        name="Cloud Preset", default=DEFAULT_CLOUD_PRESET, search=_cloud_preset_names,
        description="Cloud preset used by Add Cloud (presets/clouds/*.toml)")
    cloud_base_m: FloatProperty(
        name="Cloud Base", default=1500.0, min=0.0, max=20000.0, unit="LENGTH",
        description="Altitude of a new cloud's base in metres")
    cloud_size_m: FloatProperty(
        name="Cloud Size", default=800.0, min=1.0, max=50000.0, unit="LENGTH",
        description="Footprint width of a new cloud in metres")
    cloud_voxel_size_m: FloatProperty(
        name="Voxel Size", default=ranges.DEFAULT_VOXEL_SIZE_M, min=ranges.VOXEL_SIZE_M[0],
        max=ranges.VOXEL_SIZE_M[1], unit="LENGTH",
        description="Voxel size of a new cloud's density grid in metres")
    cloud_voxel_size_auto: BoolProperty(
        name="Auto Voxel Size", default=False,
        description="New clouds size their voxels from their size on screen (about one "
                    "pixel per voxel at the cloud's nearest point)")
    cloud_phase: EnumProperty(name="Phase Function", items=CLOUD_PHASES, default="MIE")

    # --- bake state (written by the bakes, read by the panel) ------------------------
    sky_baked_hash: StringProperty(name="Baked Sky Hash", default="", options={"HIDDEN"})
    sky_baked_path: StringProperty(name="Baked Sky File", default="", subtype="FILE_PATH",
                                   options={"HIDDEN"})


class SkyAddonCloudSettings(bpy.types.PropertyGroup):
    """Per-cloud settings on the metaball proxy (``object.skyaddon_cloud``)."""

    is_cloud: BoolProperty(name="Is Cloud", default=False,
                           description="This metaball is a skyaddon cloud proxy")
    preset: StringProperty(name="Preset", default=DEFAULT_CLOUD_PRESET,
                           search=_cloud_preset_names,
                           description="Cloud preset giving noise and medium settings")
    seed: IntProperty(name="Seed", default=0, min=ranges.SEED[0], max=ranges.SEED[1],
                      description="Seed of the cloud's noise (different shapes, same preset)")
    voxel_size_m: FloatProperty(name="Voxel Size", default=ranges.DEFAULT_VOXEL_SIZE_M,
                                min=ranges.VOXEL_SIZE_M[0], max=ranges.VOXEL_SIZE_M[1], unit="LENGTH",
                                description="Voxel size of the density grid in metres (used "
                                            "unless Auto Voxel Size is on)")
    voxel_size_auto: BoolProperty(
        name="Auto Voxel Size", default=False,
        description="Voxel size from the cloud's size on screen: one voxel projects to about "
                    "one pixel at its nearest point (camera and render resolution)")
    size_m: FloatProperty(name="Size", default=800.0, min=0.01, unit="LENGTH",
                          description="Footprint width the cloud was added with (scales "
                                      "the preset's noise wavelengths with the object)")
    density_scale: FloatProperty(name="Density", default=1.0, min=0.0, max=1000.0,
                                 soft_max=10.0,
                                 description="Multiplier of the preset's peak extinction")
    volume_object: PointerProperty(name="Volume", type=bpy.types.Object,
                                   description="The baked Volume object of this cloud")
    baked_hash: StringProperty(name="Baked Hash", default="", options={"HIDDEN"})
    baked_path: StringProperty(name="Baked File", default="", subtype="FILE_PATH",
                               options={"HIDDEN"})


def _cloud_type_names(_self, _context, edit_text):
    from ..kernels.clouds import cloud_types
    return [name for name in cloud_types.type_names() if edit_text.lower() in name.lower()]


class SkyAddonFieldSettings(bpy.types.PropertyGroup):
    """A cloud field on the object that gives its region (``object.skyaddon_field``): an
    empty (its display size × scale) or a mesh such as a plane (its world bounds in x, y).
    The field stays parametric: Bake Clouds regenerates it from these settings and bakes
    only the clouds that changed (``kernels.clouds.population``)."""

    is_field: BoolProperty(name="Is Cloud Field", default=False,
                           description="This object is the region of a skyaddon cloud field")
    cloud_type: StringProperty(
        name="Type", default=ranges.DEFAULT_FIELD_TYPE, search=_cloud_type_names,
        description="Cloud type of the field (cumulus picks humilis, mediocris or congestus "
                    "by size; kernels/clouds/cloud_types.py)")
    second_type: StringProperty(
        name="Second Type", default="", search=_cloud_type_names,
        description="Optional second type of the mix (another layer: altocumulus, cirrus)")
    second_weight: FloatProperty(
        name="Weight", default=0.5, min=0.0, max=10.0,
        description="Share of the coverage of the second type relative to the first (1)")
    coverage: FloatProperty(
        name="Coverage", default=ranges.DEFAULT_FIELD_COVERAGE, min=0.0, max=1.0, subtype="FACTOR",
        description="Fraction of the region covered by cloud seen from below")
    size_min_m: FloatProperty(
        name="Smallest", default=0.0, min=0.0, max=50000.0, unit="LENGTH",
        description="Smallest cloud size (square root of its area seen from below); 0 = the type's default")
    size_max_m: FloatProperty(
        name="Largest", default=0.0, min=0.0, max=50000.0, unit="LENGTH",
        description="Largest cloud size; 0 = the type's default")
    size_exponent: FloatProperty(
        name="Size Exponent", default=1.7, min=0.5, max=4.0,
        description="b of the size distribution n(l) ∝ l^-b (1.7 for shallow cumulus, Neggers et al. 2003)")
    spacing: FloatProperty(
        name="Spacing", default=1.0, min=0.5, max=10.0,
        description="Exclusion radius over footprint radius: 1 = clouds may touch, never overlap")
    clustering: FloatProperty(
        name="Clustering", default=0.0, min=0.0, max=1.0, subtype="FACTOR",
        description="0 = clouds spread uniformly, 1 = gathered in clusters")
    shear_tilt_deg: FloatProperty(
        name="Shear Tilt", default=0.0, min=0.0, max=60.0,
        description="Tilt of the clouds with height (wind shear) in degrees")
    shear_azimuth_deg: FloatProperty(
        name="Shear Direction", default=90.0, min=0.0, max=360.0,
        description="Compass direction the cloud tops lean to (and cirrus fibres lie along), "
                    "clockwise from north")
    base_altitude_m: FloatProperty(
        name="Cloud Base", default=0.0, min=0.0, max=20000.0, unit="LENGTH",
        description="Base of the first type's clouds in metres; 0 = the type's typical base")
    seed: IntProperty(name="Seed", default=0, min=ranges.SEED[0], max=ranges.SEED[1],
                      description="Seed of the field: positions, sizes and every cloud's noise")
    voxel_size_auto: BoolProperty(
        name="Auto Voxel Size", default=True,
        description="Each cloud's voxels about one pixel at its nearest point in view (four at the "
                    "preview quality level); clouds outside the camera's view are left out")
    voxel_size_m: FloatProperty(name="Voxel Size", default=40.0, min=ranges.VOXEL_SIZE_M[0],
                                max=ranges.VOXEL_SIZE_M[1], unit="LENGTH",
                                description="Voxel size of every cloud (used unless Auto Voxel Size is on)")
    editable_clouds: StringProperty(
        name="Made Editable", default="", options={"HIDDEN"},
        description="Clouds of the field turned into metaball proxies (comma separated); "
                    "the field no longer bakes them")
    baked_hash: StringProperty(name="Baked Hash", default="", options={"HIDDEN"})
    baked_index: StringProperty(name="Baked Index", default="", subtype="FILE_PATH", options={"HIDDEN"})


CLASSES = (SkyAddonSceneSettings, SkyAddonCloudSettings, SkyAddonFieldSettings)


def register_properties():
    bpy.types.Scene.skyaddon = PointerProperty(type=SkyAddonSceneSettings)
    bpy.types.Object.skyaddon_cloud = PointerProperty(type=SkyAddonCloudSettings)
    bpy.types.Object.skyaddon_field = PointerProperty(type=SkyAddonFieldSettings)


def unregister_properties():
    del bpy.types.Object.skyaddon_field
    del bpy.types.Object.skyaddon_cloud
    del bpy.types.Scene.skyaddon


def find_role(collection, role):
    """The first data-block of ``collection`` (e.g. ``bpy.data.worlds``) the add-on tagged ``role``."""
    for item in collection:
        if item.get(ROLE_KEY) == role:
            return item
    return None


def scene_settings(context_or_scene):
    """``(scene, scene.skyaddon)`` from a Context or a Scene."""
    scene = getattr(context_or_scene, "scene", None)
    if scene is None or not isinstance(context_or_scene, bpy.types.Context):
        scene = context_or_scene
    if not isinstance(scene, bpy.types.Scene):
        raise TypeError(f"context_or_scene: expected a bpy Context or Scene, got {scene!r}")
    return scene, scene.skyaddon
