"""Scene descriptions of ``presets/scenes/*.toml``, parsed and validated (no bpy).

A scene file names everything the default scenes need and nothing else: the sky
settings, the procedural city, the camera and the clouds.  Lengths are metres,
angles degrees; the sun azimuth is measured as Blender's Sun Position add-on does
(clockwise from north, north = +Y, east = +X, so west = 270 degrees).

Every error names the file and the field (``skyline-sunset.toml: city.height_max_m:
must be >= city.height_min_m (12), got 5``) so a typo in a preset is found at once.
"""
import dataclasses
import os
import tomllib

from ...kernels import common
from ...kernels.sky.geometry import DEFAULT_SUN_AZIMUTH_DEG, DEFAULT_SUN_ELEVATION_DEG, SUN_ELEVATION_RANGE_DEG

PRESET_DIR = common.preset_dir("scenes")


class SceneSpecError(ValueError):
    """A scene preset that is missing, unreadable or has an invalid field."""


@dataclasses.dataclass(frozen=True)
class SkySpec:
    model: str = "spectral"              # "spectral" (kernels.sky physical model) or "preetham"
    atmosphere: str = ""                 # kernels.atmosphere preset; "" = the add-on default
    density_multipliers: tuple = ()      # ((species name, multiplier), ...)
    turbidity: float = 3.0               # Preetham only
    ground_albedo: float = 0.1
    altitude_m: float = 0.0
    sun_elevation_deg: float = DEFAULT_SUN_ELEVATION_DEG
    sun_azimuth_deg: float = DEFAULT_SUN_AZIMUTH_DEG


@dataclasses.dataclass(frozen=True)
class CitySpec:
    seed: int = 0
    blocks_x: int = 8                    # blocks along +X (across the view)
    blocks_y: int = 5                    # blocks along +Y
    block_size_m: float = 70.0
    street_width_m: float = 18.0
    lots_per_block: int = 2              # lots per block side (lots_per_block² buildings)
    setback_m: float = 3.0               # gap between a building and its lot edge
    height_min_m: float = 10.0
    height_max_m: float = 280.0
    downtown_radius_m: float = 250.0     # tall buildings concentrate within this distance of a centre
    downtown_centers_m: tuple = ((0.0, 0.0),)  # city-local (x, y) of the tall clusters
    tier_probability: float = 0.5        # chance that a tall building (> 100 m) gets a narrower top tier
    center_m: tuple = (0.0, 0.0)
    rotation_z_deg: float = 0.0
    river_width_m: float = 0.0           # 0 = no river; else a water strip on the camera side
    lit_window_fraction: float = 0.0     # windows glowing (twilight); 0 = none


@dataclasses.dataclass(frozen=True)
class CameraSpec:
    location_m: tuple = (0.0, -1500.0, 30.0)
    look_at_m: tuple = (0.0, 0.0, 150.0)
    focal_length_mm: float = 35.0
    sensor_width_mm: float = 36.0
    clip_end_m: float = 200000.0


@dataclasses.dataclass(frozen=True)
class CloudSpec:
    preset: str
    location_m: tuple
    size_m: float = 800.0
    seed: int = 0
    voxel_size_m: float = 0.0            # 0 = the add-on's default for the quality level


@dataclasses.dataclass(frozen=True)
class FieldEntry:
    """A cloud field of a scene (``[[fields]]``): the settings of an ``object.skyaddon_field``
    on an empty spanning the region; 0 for a size, base or voxel size means the default."""
    types: tuple                          # ((type name, weight), ...), one or two
    coverage: float
    region_size_m: tuple
    region_center_m: tuple = (0.0, 0.0)
    size_min_m: float = 0.0
    size_max_m: float = 0.0
    size_exponent: float = 1.7
    spacing: float = 1.0
    clustering: float = 0.0
    shear_tilt_deg: float = 0.0
    shear_azimuth_deg: float = 90.0
    base_altitude_m: float = 0.0          # of the first type
    seed: int = 0
    voxel_size_m: float = 0.0             # 0 = about one pixel per voxel (auto)


@dataclasses.dataclass(frozen=True)
class SceneSpec:
    name: str
    description: str
    sky: SkySpec
    city: CitySpec
    camera: CameraSpec
    clouds: tuple
    source_path: str = ""
    fields: tuple = ()

    def with_sun(self, elevation_deg=None, azimuth_deg=None):
        """A copy with the sun moved (``None`` keeps a value)."""
        sky = self.sky
        if elevation_deg is not None:
            sky = dataclasses.replace(sky, sun_elevation_deg=_checked(
                self.name, common.number, elevation_deg, "sky.sun_elevation_deg", *SUN_ELEVATION_RANGE_DEG))
        if azimuth_deg is not None:
            sky = dataclasses.replace(sky, sun_azimuth_deg=float(azimuth_deg) % 360.0)
        return dataclasses.replace(self, sky=sky)

    def without_clouds(self):
        return dataclasses.replace(self, clouds=(), fields=())

    def to_dict(self):
        """JSON-serialisable form (what the pipeline writes into its report)."""
        return dataclasses.asdict(self)


def list_scenes(preset_dir=PRESET_DIR):
    """Names of the built-in scenes (the ``presets/scenes/*.toml`` file stems), sorted."""
    return common.list_preset_names(preset_dir)


def load_scene_spec(name, preset_dir=PRESET_DIR):
    """Parse and validate the built-in scene ``name``; raises :class:`SceneSpecError`."""
    try:
        common.preset_name(name, "scene")   # a plain name, never a path
    except ValueError as exc:
        raise SceneSpecError(str(exc)) from None
    known = list_scenes(preset_dir)
    if name not in known:
        raise SceneSpecError(f"scene: unknown scene {name!r}; known scenes: {', '.join(known) or 'none'}")
    path = os.path.join(preset_dir, name + ".toml")
    try:
        with open(path, "rb") as handle:
            data = tomllib.load(handle)
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise SceneSpecError(f"{os.path.basename(path)}: cannot read: {exc}") from None
    return parse_scene_spec(data, label=os.path.basename(path), source_path=path, default_name=name)


# --- validation helpers -------------------------------------------------------------------

def _fail(label, field, message):
    raise SceneSpecError(f"{label}: {field}: {message}")


def _checked(label, check, value, field, *args, **kwargs):
    """``check(value, field, ...)`` of :mod:`kernels.common`, its error prefixed with the file."""
    try:
        return check(value, field, *args, **kwargs)
    except ValueError as exc:
        raise SceneSpecError(f"{label}: {exc}") from None


class _Table:
    """One TOML table; every read checks the type and records which keys were used."""

    def __init__(self, data, prefix, label):
        if not isinstance(data, dict):
            _fail(label, prefix.rstrip("."), f"expected a table, got {type(data).__name__}")
        self.data, self.prefix, self.label, self.used = data, prefix, label, set()

    def field(self, key):
        return self.prefix + key

    def number(self, key, default, *, low=None, high=None, low_open=False):
        self.used.add(key)
        return _checked(self.label, common.number, self.data.get(key, default), self.field(key), low, high,
                        low_open=low_open)

    def integer(self, key, default, *, low=None, high=None):
        self.used.add(key)
        return _checked(self.label, common.integer, self.data.get(key, default), self.field(key), low, high)

    def string(self, key, default, *, choices=None):
        self.used.add(key)
        value = _checked(self.label, common.string, self.data.get(key, default), self.field(key),
                         allow_empty=True)
        if choices is not None:
            _checked(self.label, common.choice, value, self.field(key), choices)
        return value

    def vector(self, key, default, length):
        self.used.add(key)
        return _checked(self.label, common.vector, self.data.get(key, default), self.field(key), length)

    def table(self, key):
        self.used.add(key)
        return _Table(self.data.get(key, {}), self.prefix + key + ".", self.label)

    def finish(self):
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            _fail(self.label, self.field(unknown[0]), "unknown field (check the spelling)")


def _centers(table, label):
    table.used.add("downtown_centers_m")
    value = table.data.get("downtown_centers_m", [[0.0, 0.0]])
    field = table.field("downtown_centers_m")
    if not isinstance(value, list) or not value:
        _fail(label, field, f"expected a non-empty list of [x, y] pairs, got {value!r}")
    return tuple(_checked(label, common.vector, pair, field, 2) for pair in value)


def parse_scene_spec(data, *, label="scene", source_path="", default_name=""):
    """Validate a parsed TOML document into a :class:`SceneSpec`."""
    root = _Table(data, "", label)
    name = root.string("name", default_name)
    if not name:
        _fail(label, "name", "must not be empty")
    description = root.string("description", "")

    sky_t = root.table("sky")
    multipliers_t = sky_t.table("density_multipliers")
    multipliers = tuple(sorted(
        (species, multipliers_t.number(species, 1.0, low=0.0, high=1000.0))
        for species in list(multipliers_t.data)))
    multipliers_t.finish()
    sky = SkySpec(
        model=sky_t.string("model", "spectral", choices=("spectral", "preetham")),
        atmosphere=sky_t.string("atmosphere", ""),
        density_multipliers=multipliers,
        turbidity=sky_t.number("turbidity", 3.0, low=1.0, high=20.0),
        ground_albedo=sky_t.number("ground_albedo", 0.1, low=0.0, high=1.0),
        altitude_m=sky_t.number("altitude_m", 0.0, low=0.0, high=100000.0),
        sun_elevation_deg=sky_t.number("sun_elevation_deg", DEFAULT_SUN_ELEVATION_DEG,
                                       low=SUN_ELEVATION_RANGE_DEG[0], high=SUN_ELEVATION_RANGE_DEG[1]),
        sun_azimuth_deg=sky_t.number("sun_azimuth_deg", DEFAULT_SUN_AZIMUTH_DEG, low=-360.0, high=360.0) % 360.0,
    )
    sky_t.finish()

    city_t = root.table("city")
    height_min = city_t.number("height_min_m", 10.0, low=1.0, high=2000.0)
    city = CitySpec(
        seed=city_t.integer("seed", 0, low=0),
        blocks_x=city_t.integer("blocks_x", 8, low=1, high=200),
        blocks_y=city_t.integer("blocks_y", 5, low=1, high=200),
        block_size_m=city_t.number("block_size_m", 70.0, low=1.0, high=10000.0),
        street_width_m=city_t.number("street_width_m", 18.0, low=0.0, high=1000.0),
        lots_per_block=city_t.integer("lots_per_block", 2, low=1, high=10),
        setback_m=city_t.number("setback_m", 3.0, low=0.0, high=100.0),
        height_min_m=height_min,
        height_max_m=city_t.number("height_max_m", 280.0, low=height_min, high=2000.0),
        downtown_radius_m=city_t.number("downtown_radius_m", 250.0, low=0.0, low_open=True),
        downtown_centers_m=_centers(city_t, label),
        tier_probability=city_t.number("tier_probability", 0.5, low=0.0, high=1.0),
        center_m=city_t.vector("center_m", (0.0, 0.0), 2),
        rotation_z_deg=city_t.number("rotation_z_deg", 0.0, low=-360.0, high=360.0),
        river_width_m=city_t.number("river_width_m", 0.0, low=0.0, high=100000.0),
        lit_window_fraction=city_t.number("lit_window_fraction", 0.0, low=0.0, high=1.0),
    )
    if city.block_size_m / city.lots_per_block <= 2.0 * city.setback_m:
        _fail(label, "city.setback_m", f"leaves no building: lots are {city.block_size_m / city.lots_per_block:g} m "
                                       f"wide, setback {city.setback_m:g} m on each side")
    city_t.finish()

    camera_t = root.table("camera")
    camera = CameraSpec(
        location_m=camera_t.vector("location_m", CameraSpec.location_m, 3),
        look_at_m=camera_t.vector("look_at_m", CameraSpec.look_at_m, 3),
        focal_length_mm=camera_t.number("focal_length_mm", 35.0, low=1.0, high=5000.0),
        sensor_width_mm=camera_t.number("sensor_width_mm", 36.0, low=1.0, high=200.0),
        clip_end_m=camera_t.number("clip_end_m", 200000.0, low=1.0, high=1e9),
    )
    if camera.location_m == camera.look_at_m:
        _fail(label, "camera.look_at_m", "must differ from camera.location_m")
    camera_t.finish()

    root.used.add("clouds")
    clouds_data = data.get("clouds", [])
    if not isinstance(clouds_data, list):
        _fail(label, "clouds", "expected an array of tables ([[clouds]])")
    clouds = []
    for index, entry in enumerate(clouds_data):
        cloud_t = _Table(entry, f"clouds[{index}].", label)
        preset = cloud_t.string("preset", "cumulus-humilis")
        if not preset:
            _fail(label, cloud_t.field("preset"), "must not be empty")
        clouds.append(CloudSpec(
            preset=preset,
            location_m=cloud_t.vector("location_m", None, 3),
            size_m=cloud_t.number("size_m", 800.0, low=0.0, low_open=True),
            seed=cloud_t.integer("seed", 0, low=0),
            voxel_size_m=cloud_t.number("voxel_size_m", 0.0, low=0.0),
        ))
        cloud_t.finish()
    fields = _fields(root, data, label)
    root.finish()
    return SceneSpec(name=name, description=description, sky=sky, city=city, camera=camera,
                     clouds=tuple(clouds), source_path=source_path, fields=fields)


def _fields(root, data, label):
    """``[[fields]]``: each validated by the kernel's FieldSpec (one validation), errors
    prefixed with the file and ``fields[i]``."""
    from ...kernels.clouds.population import FieldSpec
    root.used.add("fields")
    entries = data.get("fields", [])
    if not isinstance(entries, list):
        _fail(label, "fields", "expected an array of tables ([[fields]])")
    fields = []
    for index, entry in enumerate(entries):
        t = _Table(entry, f"fields[{index}].", label)
        types_t = t.table("types")
        types = tuple((name, types_t.number(name, 1.0, low=0.0, low_open=True)) for name in list(types_t.data))
        types_t.finish()
        if not 1 <= len(types) <= 2:
            _fail(label, t.field("types"), f"expected one or two cloud types, got {len(types)}")
        field = FieldEntry(
            types=types, coverage=t.number("coverage", 0.3),
            region_size_m=t.vector("region_size_m", None, 2), region_center_m=t.vector("region_center_m", (0.0, 0.0), 2),
            size_min_m=t.number("size_min_m", 0.0, low=0.0), size_max_m=t.number("size_max_m", 0.0, low=0.0),
            size_exponent=t.number("size_exponent", 1.7), spacing=t.number("spacing", 1.0),
            clustering=t.number("clustering", 0.0), shear_tilt_deg=t.number("shear_tilt_deg", 0.0),
            shear_azimuth_deg=t.number("shear_azimuth_deg", 90.0), base_altitude_m=t.number("base_altitude_m", 0.0,
                                                                                          low=0.0),
            seed=t.integer("seed", 0, low=0), voxel_size_m=t.number("voxel_size_m", 0.0, low=0.0))
        t.finish()
        try:
            FieldSpec(region_size_m=field.region_size_m, region_center_m=field.region_center_m, types=field.types,
                      coverage=field.coverage, size_min_m=field.size_min_m or None,
                      size_max_m=field.size_max_m or None, size_exponent=field.size_exponent,
                      spacing=field.spacing, clustering=field.clustering, shear_tilt_deg=field.shear_tilt_deg,
                      shear_azimuth_deg=field.shear_azimuth_deg, seed=field.seed,
                      base_altitudes_m=((types[0][0], field.base_altitude_m),) if field.base_altitude_m else ())
        except ValueError as exc:
            raise SceneSpecError(f"{label}: fields[{index}].{exc}") from None
        fields.append(field)
    return tuple(fields)
