"""What a sky bake depends on, read from ``scene.skyaddon``: every input as a JSON-ready,
hashable dict (:func:`sky_inputs`), and the one translation of those inputs into the call
of ``kernels.sky.bake_equirect`` (:func:`kernel_call`).

Only what the scene needs is modelled (``kernels.scene_needs``): an "Auto" texture is
sized so a texel is no larger than one camera pixel (capped by the quality level); a
``sky_tolerance`` > 0 bakes the cheapest measured settings within half of it and leaves
out the species whose effect is below the other half (recorded in the bake's parameters
as ``neglected_species``).  All of these are inputs of the hash, so changing the
camera's resolution re-bakes an auto texture and nothing else does.

The sun: one vector from the settings (:func:`sun_direction_for`, through
:mod:`..convert`), rounded once for the hash; that rounded vector is what the kernel bakes.
"""
import dataclasses
import hashlib
import json
import os

import numpy as np

from ... import kernels
from ...kernels import atmosphere, common, preetham, quality_model, scene_needs
from ...kernels.sky import ms_grid, multiple_scattering
from .. import convert, ranges, scene_fit, sun_place
from .. import quality as quality_presets

WORKING_SPACE = "Linear Rec.709"
# Bumped whenever what the JSON sidecar records changes, so old cache entries re-bake.
SIDECAR_VERSION = 5
# Share of scene.skyaddon.sky_tolerance given to the sky settings' quadrature error; the
# rest goes to the species left out (the two add at most).
TOLERANCE_SHARE = 0.5
_SKY_QUALITY_CACHE = {}


def sun_direction_for(scene):
    """World-space unit vector toward the sun from the scene's settings."""
    settings = scene.skyaddon
    if settings.sun_source == "LAMP":
        lamp = settings.sun_lamp
        if lamp is None:
            raise ValueError("sun_lamp: 'Sun From' is 'Sun Lamp' but no lamp is chosen")
        return np.asarray(convert.lamp_sun_vector(lamp), dtype=float)
    if settings.sun_source in (sun_place.PLACE_TIME, sun_place.SUN_POSITION):
        return np.asarray(convert.sun_vector(*sun_place.sun_angles(scene)), dtype=float)
    return np.asarray(convert.sun_vector(settings.sun_elevation_deg, settings.sun_azimuth_deg), dtype=float)


def texture_size(scene):
    """(width, height) of the equirectangular texture.

    Explicit: the width given.  Auto: texels no larger than one pixel of the scene camera
    at its render resolution (``kernels.scene_needs.sky_texture_size``), capped by the
    quality level's width (:func:`.scene_fit.auto_sky_texture_size`); so a small render
    bakes a small sky, and a resolution change re-bakes it (the size is in the hash).
    """
    settings = scene.skyaddon
    if settings.texture_size == "EXPLICIT":
        width = int(settings.texture_width)
    else:
        cap = quality_presets.load_quality(settings.quality).sky_texture_width
        width = scene_fit.auto_sky_texture_size(scene, cap)[0]
    if width < 16 or width % 2:
        raise ValueError(f"texture_width: must be an even number >= 16, got {width}")
    return width, width // 2


def sky_quality_settings(tolerance):
    """Kernel sky settings for a relative sky tolerance (``scene.skyaddon.sky_tolerance``).

    0: None (the kernel's converged defaults).  Otherwise the cheapest measured settings
    whose worst-situation relative luminance error is within half of it (and CIEDE2000
    ≤ 1), ``kernels.scene_needs.choose_sky_quality``; the other half is the budget of the
    species left out (:func:`neglected_species`).  The two relative errors add at most
    (triangle inequality), so the bake stays within the whole tolerance.  A tolerance
    tighter than anything measured is refused naming ``sky_tolerance``.
    """
    tolerance = ranges.check("sky_tolerance", tolerance)
    if tolerance == 0.0:
        return None
    # The panel asks on every redraw: remember the choice per tolerance and table version.
    try:
        stamp = os.stat(quality_model.MEASURED_SKY_ERRORS_PATH).st_mtime_ns
    except OSError:
        stamp = None
    key = (tolerance, stamp)
    if key not in _SKY_QUALITY_CACHE:
        try:
            _SKY_QUALITY_CACHE[key] = scene_needs.choose_sky_quality(TOLERANCE_SHARE * tolerance)
        except ValueError as exc:
            raise ValueError(f"sky_tolerance: {exc}") from None
    return dict(_SKY_QUALITY_CACHE[key])


def multiple_scattering_choice(quality, choice=None):
    """{"method", "orders"} of the sky's multiple scattering (kernels.sky.multiple_scattering).

    With a sky tolerance, the method and order count that ``choose_sky_quality`` chose with
    the rest of the settings; otherwise the quality level's ``[sky]`` (preview and final:
    accurate, 6 orders).
    """
    if choice and "multiple_scattering" in choice:
        return {"method": choice["multiple_scattering"], "orders": int(choice["orders"])}
    preset = quality_presets.load_quality(quality)
    return {"method": preset.sky_multiple_scattering, "orders": int(preset.sky_multiple_scattering_orders)}


def multiple_scattering_setting(inputs):
    """The kernels' ``multiple_scattering=`` argument for these sky inputs (the one conversion of
    inputs["multiple_scattering"]; the sky bake and the aerial perspective both use it)."""
    multiple = inputs.get("multiple_scattering")
    if not multiple:
        return "off"
    return {"method": multiple["method"], "max_order": int(multiple["orders"])}


def multiple_scattering_tables(inputs):
    """Everything the multiple-scattering tables and gather of these inputs are computed with
    beyond the method and orders (table sizes, quadrature, gather, the grid's constants), so a
    changed default re-bakes the sky instead of reusing a bake made with the old tables; None
    when off."""
    settings = multiple_scattering.settings_from(multiple_scattering_setting(inputs))
    if settings.method == "off":
        return None
    return dict(settings.as_dict(), grid=ms_grid.signature())


def multiple_scattering_expected_error(method, orders):
    """The measured max relative error (worst situation) of a multiple-scattering setting, or
    None when the table has no such row (kernels/data/measured_sky_errors.toml)."""
    try:
        rows = quality_model.load_measured_multiple_scattering_errors()
    except (OSError, ValueError):
        return None
    for row in rows:
        if row["multiple_scattering"] == method and (method != "accurate" or int(row["orders"]) == int(orders)):
            return float(row["relative_max"])
    return None


def _preset_file_digest(folder, name):
    """sha256 of ``presets/<folder>/<name>.toml`` if it exists (a preset edit re-bakes)."""
    path = common.preset_path(folder, name)
    if not os.path.isfile(path):
        return None
    with open(path, "rb") as handle:
        return hashlib.sha256(handle.read()).hexdigest()


def sky_inputs(scene, sun_dir=None, sky_settings=None):
    """Every input of the sky bake as a JSON-serialisable dict (validated).

    ``sun_dir`` (default: the scene's sun, :func:`sun_direction_for`) and ``sky_settings``
    (default: :func:`sky_quality_settings` of the scene's tolerance) let a time-lapse bake
    its key elevations with the settings chosen for the whole sequence (``.time_lapse``).
    """
    settings = scene.skyaddon
    width, height = texture_size(scene)
    sun_dir = sun_direction_for(scene) if sun_dir is None else np.asarray(sun_dir, dtype=float)
    inputs = {
        "model": settings.sky_model,
        "sun_direction": [round(float(c), 9) for c in sun_dir],
        "width": width,
        "height": height,
        "altitude_m": round(float(settings.altitude_m), 6),
        "working_space": WORKING_SPACE,
    }
    if settings.sky_model == "PHYSICAL":
        name = settings.atmosphere_preset
        available = atmosphere.list_presets()
        if name not in available:
            raise ValueError(f"atmosphere_preset: unknown preset {name!r}; available: "
                             f"{', '.join(available)}")
        inputs["atmosphere"] = name
        inputs["atmosphere_file_sha256"] = _preset_file_digest("atmosphere", name)
        inputs["density_multipliers"] = {
            "air": round(float(settings.air_density), 9),
            "aerosol": round(float(settings.aerosol_density), 9),
            "ozone": round(float(settings.ozone_density), 9),
        }
        inputs["ground_albedo"] = round(float(settings.ground_albedo), 9)
        tolerance = round(float(settings.sky_tolerance), 9)
        inputs["sky_tolerance"] = tolerance
        choice = sky_quality_settings(tolerance) if sky_settings is None else sky_settings
        inputs["sky_settings"] = None if not choice else {
            key: choice[key] for key in ("wavelengths", "view_steps", "table", "expected_error")}
        inputs["multiple_scattering"] = multiple_scattering_choice(settings.quality, choice)
        inputs["multiple_scattering_tables"] = multiple_scattering_tables(inputs)
    else:
        inputs["turbidity"] = round(float(settings.turbidity), 9)
    inputs["kernel_version"] = getattr(kernels, "KERNEL_VERSION", "0")
    inputs["sidecar_version"] = SIDECAR_VERSION
    return inputs


def inputs_hash(inputs):
    """16 hex digits of sha256 over the canonical JSON of the inputs."""
    text = json.dumps(inputs, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def build_model(inputs):
    """The kernel model object (Atmosphere or Preetham) for ``sky_inputs``."""
    if inputs["model"] == "PHYSICAL":
        model = atmosphere.load_preset(inputs["atmosphere"])
        present = {species.name for species in model.species}
        multipliers = {k: v for k, v in inputs["density_multipliers"].items() if k in present}
        model = model.with_density_multipliers(multipliers)
        return model.with_ground_albedo(inputs["ground_albedo"])
    return preetham.Preetham(inputs["turbidity"])


def neglected_species(inputs, model, sun_dir):
    """Species of ``model`` whose removal changes the sky by less than half the tolerance
    (``kernels.scene_needs.negligible_species``; see :func:`sky_quality_settings`), [] when the tolerance is 0 or the model
    is not spectral.  Species already at zero density are not listed (nothing to drop)."""
    tolerance = inputs.get("sky_tolerance", 0.0)
    if inputs["model"] != "PHYSICAL" or not tolerance:
        return []
    names = scene_needs.negligible_species(model, sun_dir,
                                           tolerance=(1.0 - TOLERANCE_SHARE) * tolerance,
                                           altitude_m=inputs["altitude_m"])
    present = {s.name for s in model.species if s.density_multiplier != 0.0}
    return [name for name in names if name in present]


@dataclasses.dataclass
class KernelCall:
    """``kernels.sky.bake_equirect(model, sun_dir, width, height, **kwargs)`` for some inputs."""

    model: object                # Atmosphere (neglected species at density 0) or Preetham
    sun_dir: np.ndarray          # (3,) the inputs' rounded unit vector toward the sun
    width: int
    height: int
    kwargs: dict
    neglected: list              # species left out (their effect is below the tolerance)


def kernel_call(inputs):
    """The kernel call that bakes ``inputs`` (the only place inputs become kernel arguments)."""
    sun_dir = np.asarray(inputs["sun_direction"], dtype=float)
    model = build_model(inputs)
    kwargs = {"altitude_m": inputs["altitude_m"], "working_space": inputs["working_space"]}
    neglected = neglected_species(inputs, model, sun_dir)
    if neglected:
        model = model.with_density_multipliers({name: 0.0 for name in neglected})
    settings = inputs.get("sky_settings")
    if settings:
        kwargs.update(quality_model.SkySettings(settings["wavelengths"], settings["view_steps"],
                                                settings["table"]).bake_arguments())
    if inputs["model"] == "PHYSICAL":
        kwargs["multiple_scattering"] = multiple_scattering_setting(inputs)
    return KernelCall(model, sun_dir, inputs["width"], inputs["height"], kwargs, neglected)


def bake_arguments(scene):
    """``(model, sun_dir, width, height, kwargs)`` exactly as Bake Sky calls the kernel."""
    call = kernel_call(sky_inputs(scene))
    return call.model, call.sun_dir, call.width, call.height, call.kwargs
