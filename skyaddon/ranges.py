"""The range and default of every value a user sets (panel property or command-line option),
defined once: ``properties.py`` builds its Blender properties from them and
``pipeline/request.py`` and ``cli.py`` validate requests against them.

No ``bpy`` here, so the command line can check its options before Blender does any work.
"""
from ..kernels import common, limits, sun_time
from ..kernels.sky import geometry

SUN_ELEVATION_DEG = geometry.SUN_ELEVATION_RANGE_DEG
"""[−90°, 90°]: the sun may be set (twilight and night skies are baked too)."""
DEFAULT_SUN_ELEVATION_DEG = geometry.DEFAULT_SUN_ELEVATION_DEG
SUN_AZIMUTH_DEG = (0.0, 360.0)
"""Compass azimuth, clockwise from north; requests may give any finite angle (taken mod 360)."""
DEFAULT_SUN_AZIMUTH_DEG = geometry.DEFAULT_SUN_AZIMUTH_DEG
VOXEL_SIZE_M = (0.01, 1000.0)
"""Cloud voxel edge in metres: 1 cm (a small test cloud) to 1 km (a cloud field seen from orbit)."""
DEFAULT_VOXEL_SIZE_M = 10.0
SKY_TOLERANCE = (0.0, 1.0)
"""Allowed relative sky error (0.01 = 1 %); 0 = the kernels' converged defaults."""
SEED = limits.COUNT_LIMITS["seed"][:2]
"""Noise seeds, 0 to 2³¹ − 1: Blender stores them in a signed 32-bit IntProperty, and the
cloud kernel accepts exactly this range (kernels.limits)."""
SKY_TEXTURE_WIDTH_PX = (16, 16384)
"""Explicit sky texture widths (even; height = width / 2)."""
RESOLUTION_PX = (4, 65536)
"""Render width and height: Blender's own limits of ``render.resolution_x/y``."""
SAMPLES = (1, 1 << 24)
"""Cycles samples: Blender's own limit of ``cycles.samples``."""
FRAMES = (1, sun_time.MAX_TIME_LAPSE_FRAMES)
"""Frames of one ``--frames`` sweep or ``--time`` time-lapse."""
AERIAL_MODES = ("AUTO", "ON", "OFF")
"""Aerial perspective: on when the scene's haze exceeds the tolerance (AUTO), always, never."""
AERIAL_TOLERANCE = (0.0, 1.0)
"""Haze (1 − transmittance of the farthest visible geometry) below which AUTO leaves it off."""
DEFAULT_AERIAL_TOLERANCE = 0.05
"""5 %: AUTO leaves out air that dims the farthest visible geometry by less than this (a
scene a few hundred metres deep): on earth-clear it switches on beyond about 580 m of
air, with the default scene's 1.5× aerosol beyond about 410 m (tests/test_aerial_blender.py
checks 300 m off and 20 km on)."""

DEFAULT_FIELD_TYPE = "cumulus"
DEFAULT_FIELD_COVERAGE = 0.3
DEFAULT_FIELD_SIZE_M = 20000.0
"""A new cloud field's region edge (m) when no plane or empty gives one."""
FIELD_SECTOR_DEG = 5.0
"""Aerial perspective gives a cloud field's clouds one slice of its table per this many
degrees of camera azimuth, along the sector's centre (every cloud within 2.5° of it; 5° off, a
slice differs from the whole table by 1.2 % at a 3° sun: docs/NUMERICS.md, "Clouds: their own
material"); merged field grids are split by the same sectors."""

RANGES = {
    "sun_elevation_deg": SUN_ELEVATION_DEG,
    "voxel_size_m": VOXEL_SIZE_M,
    "sky_tolerance": SKY_TOLERANCE,
    "seed": SEED,
    "sky_texture_width": SKY_TEXTURE_WIDTH_PX,
    "resolution": RESOLUTION_PX,
    "samples": SAMPLES,
    "frames": FRAMES,
    "aerial_tolerance": AERIAL_TOLERANCE,
}
"""Blender clamps a property assigned outside its min/max without a word; every value a
request sets is checked against these first, so it is refused naming the option instead."""


def check(name, value, field=None):
    """``value`` validated against ``RANGES[name]``; the error names ``field`` (default ``name``)."""
    low, high = RANGES[name]
    field = name if field is None else field
    if isinstance(low, int):
        return common.integer(value, field, low, high)
    return common.number(value, field, low, high)


def check_aerial_mode(value, field="aerial_perspective"):
    """AUTO, ON or OFF from any case ("auto", "On")."""
    return common.choice(common.string(value, field).upper(), field, AERIAL_MODES)


def check_azimuth(value, field="sun_azimuth_deg"):
    """A finite azimuth in degrees, returned in [0, 360)."""
    return common.number(value, field) % 360.0
