"""Render quality levels: ``presets/quality/<name>.toml``, validated into a frozen record.

Each preset has the sections ``[render]``, ``[light_paths]``, ``[view]``, ``[sky]``,
``[clouds]`` and ``[expected]`` (the measured render time and relative RMS error the
panel shows; docs/TRADEOFFS_CYCLES.md); every key is required, typed and range-checked, and unknown keys are
refused, so a typo in a preset fails loudly with the field's dotted name
(``light_paths.volume_bounces``) instead of silently rendering with a default.
This module does not import ``bpy``: the CLI validates ``--quality`` before Blender work.
"""
import dataclasses
import os
import tomllib

from ..kernels import common, quality_model

PRESET_DIR = common.preset_dir("quality")

MULTIPLE_SCATTERING_METHODS = quality_model.MULTIPLE_SCATTERING_METHODS

# The view transforms of Blender 5.0's default OCIO config that suit an HDR sky.
VIEW_TRANSFORMS = ("AgX", "Filmic", "Standard", "Khronos PBR Neutral", "Filmic Log", "Raw")


@dataclasses.dataclass(frozen=True)
class QualityPreset:
    name: str
    description: str
    resolution_x: int
    resolution_y: int
    samples: int
    adaptive_threshold: float        # Cycles noise threshold; 0 disables adaptive sampling
    adaptive_min_samples: int
    time_limit_s: float              # 0 = no limit
    denoise: bool                    # OpenImageDenoise on the final render
    max_bounces: int
    diffuse_bounces: int
    glossy_bounces: int
    transmission_bounces: int
    transparent_bounces: int
    volume_bounces: int              # used only when the scene has clouds
    clamp_direct_display: float      # display-referred (after film exposure); 0 = no clamping
    clamp_indirect_display: float
    light_tree: bool
    view_transform: str
    look: str
    sky_texture_width: int           # equirectangular width in pixels; height = width / 2
    sky_multiple_scattering: str     # "off", "fast" or "accurate" (kernels.sky.multiple_scattering)
    sky_multiple_scattering_orders: int  # highest scattering order of "accurate"
    volume_clipping: float           # Volume data render clipping (Cycles drops σt below it)
    field_pixels_per_voxel: float    # cloud fields' automatic voxels: pixels per voxel edge at each cloud's nearest point in view
    field_step_rate: float           # cloud fields' ray-marching step in voxels (each field volume's step size)
    volume_biased: bool              # Cycles' biased ray marching instead of null scattering
    volume_step_rate: float          # ray-marching step = rate × voxel size (biased only)
    expected_render_time_s: float    # measured (docs/TRADEOFFS_CYCLES.md, the preset's comments)
    expected_rms_error: float        # display-referred RMSE (fraction of white) vs a converged reference


# (section, key, python type, minimum, maximum, QualityPreset field)
_SCHEMA = (
    ("render", "resolution_x", int, 4, 16384, "resolution_x"),
    ("render", "resolution_y", int, 4, 16384, "resolution_y"),
    ("render", "samples", int, 1, 1 << 24, "samples"),
    ("render", "adaptive_threshold", float, 0.0, 1.0, "adaptive_threshold"),
    ("render", "adaptive_min_samples", int, 0, 4096, "adaptive_min_samples"),
    ("render", "time_limit_s", float, 0.0, 86400.0, "time_limit_s"),
    ("render", "denoise", bool, None, None, "denoise"),
    ("light_paths", "max_bounces", int, 0, 1024, "max_bounces"),
    ("light_paths", "diffuse_bounces", int, 0, 1024, "diffuse_bounces"),
    ("light_paths", "glossy_bounces", int, 0, 1024, "glossy_bounces"),
    ("light_paths", "transmission_bounces", int, 0, 1024, "transmission_bounces"),
    ("light_paths", "transparent_bounces", int, 0, 1024, "transparent_bounces"),
    ("light_paths", "volume_bounces", int, 0, 1024, "volume_bounces"),
    ("light_paths", "clamp_direct_display", float, 0.0, 1e6, "clamp_direct_display"),
    ("light_paths", "clamp_indirect_display", float, 0.0, 1e6, "clamp_indirect_display"),
    ("light_paths", "light_tree", bool, None, None, "light_tree"),
    ("view", "view_transform", str, None, None, "view_transform"),
    ("view", "look", str, None, None, "look"),
    ("sky", "texture_width", int, 16, 16384, "sky_texture_width"),
    ("sky", "multiple_scattering", str, None, None, "sky_multiple_scattering"),
    ("sky", "multiple_scattering_orders", int, 2, 64, "sky_multiple_scattering_orders"),
    ("clouds", "volume_clipping", float, 0.0, 1.0, "volume_clipping"),
    ("clouds", "field_pixels_per_voxel", float, 0.25, 64.0, "field_pixels_per_voxel"),
    ("clouds", "field_step_rate", float, 0.25, 64.0, "field_step_rate"),
    ("light_paths", "volume_biased", bool, None, None, "volume_biased"),
    ("light_paths", "volume_step_rate", float, 0.01, 100.0, "volume_step_rate"),
    ("expected", "render_time_s", float, 0.0, 1e7, "expected_render_time_s"),
    ("expected", "rms_error", float, 0.0, 100.0, "expected_rms_error"),
)


class QualityError(ValueError):
    """A quality preset that is missing, malformed or out of range; names the field."""


def list_quality():
    """Names of the quality presets (``presets/quality/*.toml``), sorted."""
    return common.list_preset_names(PRESET_DIR)


_CHECKS = {int: common.integer, float: common.number}


def _check(value, section, key, kind, low, high, source):
    field = f"{section}.{key}"
    try:
        if kind is bool:
            return common.boolean(value, field)
        if kind is str:
            return common.string(value, field)
        return _CHECKS[kind](value, field, low, high)
    except ValueError as exc:
        raise QualityError(f"{source}: {exc}") from None


def parse_quality(name, data, source="<data>"):
    """A QualityPreset from a parsed TOML table; QualityError names any bad field."""
    if not isinstance(data, dict):
        raise QualityError(f"{source}: expected a TOML table")
    known_sections = {s for s, *_ in _SCHEMA}
    for section in data:
        if section == "description":
            continue
        if section not in known_sections:
            raise QualityError(f"{source}: unknown section or key {section!r}")
        if not isinstance(data[section], dict):
            raise QualityError(f"{source}: {section} must be a table [{section}]")
        allowed = {k for s, k, *_ in _SCHEMA if s == section}
        for key in data[section]:
            if key not in allowed:
                raise QualityError(f"{source}: unknown key {section}.{key}")
    values = {"name": name, "description": str(data.get("description", name))}
    for section, key, kind, low, high, field in _SCHEMA:
        table = data.get(section, {})
        if key not in table:
            raise QualityError(f"{source}: missing {section}.{key}")
        values[field] = _check(table[key], section, key, kind, low, high, source)
    try:
        common.choice(values["view_transform"], "view.view_transform", VIEW_TRANSFORMS)
        common.choice(values["sky_multiple_scattering"], "sky.multiple_scattering", MULTIPLE_SCATTERING_METHODS)
    except ValueError as exc:
        raise QualityError(f"{source}: {exc}") from None
    # Cycles caps every path at max_bounces, volume bounces included: a smaller total
    # would silently cut the per-type budgets (and darken dense clouds).
    if values["max_bounces"] < max(values["diffuse_bounces"], values["glossy_bounces"],
                                   values["transmission_bounces"], values["volume_bounces"]):
        raise QualityError(f"{source}: light_paths.max_bounces: must be at least the "
                           "diffuse, glossy, transmission and volume bounces")
    return QualityPreset(**values)


_LOADED = {}   # (path, mtime_ns, size) -> QualityPreset: the panel asks on every redraw


def load_quality(name):
    """The validated preset ``presets/quality/<name>.toml`` (parsed once per file version)."""
    try:
        path = os.path.join(PRESET_DIR, common.preset_name(name, "quality") + ".toml")   # never a path
    except ValueError as exc:
        raise QualityError(str(exc)) from None
    try:
        status = os.stat(path)
    except OSError:
        raise QualityError(f"quality: unknown preset {name!r}; available: "
                           f"{', '.join(list_quality())}") from None
    key = (path, status.st_mtime_ns, status.st_size)
    if key not in _LOADED:
        _LOADED[key] = _read_quality(name, path)
    return _LOADED[key]


def _read_quality(name, path):
    try:
        with open(path, "rb") as handle:
            data = tomllib.load(handle)
    except tomllib.TOMLDecodeError as exc:
        raise QualityError(f"{path}: not valid TOML: {exc}") from None
    return parse_quality(name, data, source=path)
