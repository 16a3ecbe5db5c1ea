"""Model only what the scene needs: resolutions and species chosen from the camera and a tolerance.

Pure functions (no bpy); angles in radians, lengths in metres, resolutions in pixels.

* :func:`pixel_angle_rad` — the angular size of the camera's central pixel;
* :func:`sky_texture_size` — equirect width × height whose texels are no larger than that;
* :func:`cloud_voxel_size_m` — voxels that project to about one pixel at the cloud;
* :func:`negligible_species` — atmosphere species whose removal changes the sky by less
  than a tolerance;
* :func:`choose_sky_quality` — the cheapest measured sky settings within a tolerance.
"""
import math

import numpy as np

from . import colour_space, quality_model

SKY_TEXTURE_MULTIPLE = 256
SKY_TEXTURE_MIN_WIDTH = 256
SKY_TEXTURE_MAX_WIDTH = 8192          # 8192×4096 float32 RGB = 403 MB in memory
CLOUD_PIXELS_PER_VOXEL = 1.0
CLOUD_MIN_VOXELS_ACROSS = 32          # coarser loses the cloud's shape (docs/TRADEOFFS.md)
CLOUD_MAX_VOXELS_ACROSS = 1024        # 1024³ bricks ≈ 2 GiB: the cloud kernel's default limit

# The coarse bake of negligible_species and the safety factor on its estimate (see there).
COARSE_WAVELENGTHS = 24
COARSE_VIEW_STEPS = 24
COARSE_ZENITH_ROWS = 24
COARSE_AZIMUTH_COLUMNS = 24
COARSE_EFFECT_SAFETY = 1.25


def _positive(value, field, *, integer=False):
    if isinstance(value, bool):
        raise ValueError(f"{field}: expected a number, got {value!r}")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{field}: expected a number, got {value!r}") from None
    if not math.isfinite(number) or number <= 0:
        raise ValueError(f"{field}: must be finite and > 0, got {value!r}")
    if integer and number != int(number):
        raise ValueError(f"{field}: expected an integer, got {value!r}")
    return int(number) if integer else number


def _check_fov(horizontal_fov_rad):
    fov = _positive(horizontal_fov_rad, "horizontal_fov_rad")
    if fov >= math.pi:
        raise ValueError(f"horizontal_fov_rad: a perspective camera needs < π, got {horizontal_fov_rad!r}")
    return fov


def pixel_angle_rad(horizontal_fov_rad, resolution_x_px):
    """Angle (rad) subtended by the central pixel of a perspective camera.

    The image plane at focal distance f = (W/2)/tan(fov/2) pixels; the central pixel spans
    x ∈ [−½, ½] px, so it subtends 2·atan(½/f) = 2·atan(tan(fov/2)/W).  Pixels off-axis
    subtend less (by cos² of their angle), but the sky texture holds no detail finer than
    the sky itself, so the centre is the criterion.
    """
    fov = _check_fov(horizontal_fov_rad)
    width = _positive(resolution_x_px, "resolution_x_px", integer=True)
    return 2.0 * math.atan(math.tan(fov / 2.0) / width)


def sky_texture_size(horizontal_fov_rad, resolution_x_px, *, multiple=SKY_TEXTURE_MULTIPLE,
                     min_width=SKY_TEXTURE_MIN_WIDTH, max_width=SKY_TEXTURE_MAX_WIDTH):
    """(width, height) of an equirect sky whose texels subtend no more than one camera pixel.

    An equirect texel spans 2π/W in azimuth (at the horizon, less toward the poles) and
    π/H = 2π/W in zenith angle with H = W/2, so W ≥ 2π / :func:`pixel_angle_rad`.  W is
    rounded **up** to a multiple of ``multiple`` (texel never larger than a pixel) and
    clamped to [``min_width``, ``max_width``]; at the cap the texel is larger than a pixel
    (the bench shows that the smooth sky loses little there: docs/TRADEOFFS.md).
    """
    multiple = _positive(multiple, "multiple", integer=True)
    min_width = _positive(min_width, "min_width", integer=True)
    max_width = _positive(max_width, "max_width", integer=True)
    if min_width > max_width:
        raise ValueError(f"min_width ({min_width}) must be <= max_width ({max_width})")
    needed = 2.0 * math.pi / pixel_angle_rad(horizontal_fov_rad, resolution_x_px)
    width = int(math.ceil(needed / multiple - 1e-9)) * multiple
    width = max(min_width, min(max_width, width))
    width += width % 2
    return width, width // 2


def cloud_voxel_size_m(cloud_extent_m, distance_m, horizontal_fov_rad, resolution_x_px, *,
                       pixels_per_voxel=CLOUD_PIXELS_PER_VOXEL,
                       min_voxels_across=CLOUD_MIN_VOXELS_ACROSS,
                       max_voxels_across=CLOUD_MAX_VOXELS_ACROSS):
    """Voxel edge (m) that projects to ``pixels_per_voxel`` pixels at the cloud's nearest point.

    One pixel's footprint at distance d, perpendicular to the view axis, is
    d·2·tan(fov/2)/W (the image plane's width scaled to d).  A voxel of
    ``pixels_per_voxel`` (default 1) footprints at ``distance_m`` (the nearest point of
    the cloud) projects to at most that many pixels anywhere on the cloud (farther parts
    are smaller), and finer voxels add nothing the camera can resolve.  The factor 1 is the
    pixel itself; 0.5 would give Nyquist sampling of one-pixel features, at 8× the voxels.
    Clamped so the cloud (``cloud_extent_m``, its largest dimension) spans between
    ``min_voxels_across`` (its shape survives) and ``max_voxels_across`` (memory) voxels;
    a camera inside the cloud (distance 0) gets the finest.
    """
    extent = _positive(cloud_extent_m, "cloud_extent_m")
    if isinstance(distance_m, bool):
        raise ValueError(f"distance_m: expected a number, got {distance_m!r}")
    distance = float(distance_m)
    if not math.isfinite(distance) or distance < 0:
        raise ValueError(f"distance_m: must be finite and >= 0, got {distance_m!r}")
    fov = _check_fov(horizontal_fov_rad)
    width = _positive(resolution_x_px, "resolution_x_px", integer=True)
    factor = _positive(pixels_per_voxel, "pixels_per_voxel")
    lo = _positive(min_voxels_across, "min_voxels_across", integer=True)
    hi = _positive(max_voxels_across, "max_voxels_across", integer=True)
    if lo > hi:
        raise ValueError(f"min_voxels_across ({lo}) must be <= max_voxels_across ({hi})")
    footprint = distance * 2.0 * math.tan(fov / 2.0) / width
    return float(min(extent / lo, max(extent / hi, factor * footprint)))


def projected_pixels(size_m, distance_m, horizontal_fov_rad, resolution_x_px):
    """Pixels spanned by a length ``size_m`` seen face-on at ``distance_m`` (the inverse footprint)."""
    size = _positive(size_m, "size_m")
    distance = _positive(distance_m, "distance_m")
    width = _positive(resolution_x_px, "resolution_x_px", integer=True)
    # size/distance first: a subnormal distance gives inf (correct: it fills the view), not 0/0.
    return (size / distance) * width / (2.0 * math.tan(_check_fov(horizontal_fov_rad) / 2.0))


def visible_sky_directions(zenith_rows=COARSE_ZENITH_ROWS, azimuth_columns=COARSE_AZIMUTH_COLUMNS):
    """Unit directions over the sky above the horizon: rows crowd toward the horizon
    (θ = π/2·(1 − (1 − u)²), as the sky table does, kernels/sky/table.py), azimuths uniform
    over the whole circle, the horizon row itself included at 89.9°."""
    u = np.linspace(0.0, 1.0, int(zenith_rows))
    theta = np.minimum(0.5 * np.pi * (1.0 - (1.0 - u) ** 2), math.radians(89.9))
    phi = np.linspace(-np.pi, np.pi, int(azimuth_columns), endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    return np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1).reshape(-1, 3)


def species_effects(atmosphere, sun_dir, *, wavelengths=None, altitude_m=0.0, view_steps=COARSE_VIEW_STEPS,
                    directions=None, backend="auto"):
    """{species name: max over directions of |Y_without − Y| / Y}, the sky's luminance change
    when that species is removed (its density multiplier set to 0).

    Y is the CIE luminance weighting (:mod:`kernels.colour_space`) of the single-scattered
    radiance of :func:`kernels.sky.spectral_radiance` (direct march with the LUT; multiple
    scattering off: a species' share of the multiply-scattered light follows its share of
    the single-scattered light, and a multiple-scattering table per species left out
    would cost more than the bake it is meant to save);
    directions where the full sky is darker than 1 % of its mean (the Earth's shadow at
    twilight; :data:`kernels.quality_model.RELATIVE_FLOOR`) are compared against that
    floor instead, as the bench's error metric does.
    """
    from .sky import spectral_radiance

    wavelengths_nm = np.linspace(360.0, 830.0, COARSE_WAVELENGTHS) if wavelengths is None \
        else np.asarray(wavelengths, dtype=np.float64)
    dirs = visible_sky_directions() if directions is None else np.asarray(directions, dtype=np.float64)
    weights = colour_space.cmf_weights(wavelengths_nm)[1]

    def luminance(model):
        return spectral_radiance(model, wavelengths_nm, dirs, sun_dir, altitude_m, view_steps=view_steps,
                                 backend=backend, multiple_scattering="off") @ weights

    full = luminance(atmosphere)
    floor = quality_model.RELATIVE_FLOOR * max(float(full.mean()), 1e-300)
    effects = {}
    for species in atmosphere.species:
        if species.density_multiplier == 0.0:
            effects[species.name] = 0.0    # already absent: removing it changes nothing, exactly
            continue
        without = luminance(atmosphere.with_density_multipliers({species.name: 0.0}))
        effects[species.name] = float(np.max(np.abs(without - full) / np.maximum(full, floor)))
    return effects


def negligible_species(atmosphere, sun_dir, *, tolerance, wavelengths=None, altitude_m=0.0,
                       backend="auto"):
    """Names of the species whose removal changes the sky's luminance by less than
    ``tolerance`` (relative, max over the visible sky), in the atmosphere's order.

    Measured with a coarse bake: 24 wavelengths, 24 view steps, the sun LUT, on 24 × 24
    directions (rows crowded toward the horizon, where removal matters most), about
    0.05 s for all species of earth-clear with the C path.  Why coarse is enough: both
    skies (with and without the species) use the same quadrature, so their errors are
    nearly the same multiplicative factor and cancel in the ratio; what remains is the
    error of the *effect* itself.  Against the converged reference (docs/TRADEOFFS.md,
    "Model only what the scene needs") it is ≤ 1.5 % of the effect for ozone and aerosol
    at 3°, 60° and −4° (tests/test_scene_needs.py asserts ≤ 10 %), and 11 % for air at
    −4°, where the effect is 200 %, far above any useful tolerance.  A species counts as
    negligible only if ``COARSE_EFFECT_SAFETY`` (1.25) × its coarse effect is below the
    tolerance, which covers those errors with margin.  A species with zero density
    (multiplier 0, or coefficients or a profile that vanish) changes nothing and is
    always negligible.
    """
    if isinstance(tolerance, bool):
        raise ValueError(f"tolerance: expected a number, got {tolerance!r}")
    tol = float(tolerance)
    if not math.isfinite(tol) or tol < 0:
        raise ValueError(f"tolerance: must be finite and >= 0, got {tolerance!r}")
    effects = species_effects(atmosphere, sun_dir, wavelengths=wavelengths, altitude_m=altitude_m,
                              backend=backend)
    return [name for name, effect in effects.items()
            if effect == 0.0 or COARSE_EFFECT_SAFETY * effect < tol]


MAX_DELTA_E = 1.0   # CIEDE2000 ≈ 1: a just-noticeable colour difference (Sharma et al. 2005)


ERROR_KEYS = ("relative_mean", "relative_p99", "relative_max", "delta_e_mean", "delta_e_max")
MULTIPLE_SCATTERING_WAVELENGTHS = 32   # the wavelength count its rows' seconds were measured at


def combined_rows(rows, multiple_scattering_rows):
    """Every single-scattering row paired with every multiple-scattering row of the measured table.

    The single-scattering rows' errors are measured against the single-scattering reference
    (relative to its radiance, which is below the total), the multiple-scattering rows' as
    the difference they make to the total radiance with the single-scattering part held
    fixed; so by the triangle inequality their sum bounds the relative error of the
    combination against the converged total, and is what a pair reports (ΔE00 is summed
    too, a bound in the same spirit).  Cost: the single-scattering bake plus the extra
    bake time and the table time of the method, scaled from 32 wavelengths by the row's
    wavelength count (the tables are counted in every bake: a new atmosphere's cost).
    """
    out = []
    for ss in rows:
        scale = int(ss["wavelengths"]) / MULTIPLE_SCATTERING_WAVELENGTHS
        for ms in multiple_scattering_rows:
            row = dict(ss)
            row["multiple_scattering"] = ms["multiple_scattering"]
            row["orders"] = int(ms["orders"]) or quality_model.DEFAULT_ORDERS
            for key, value in ms.items():
                if key in row and (key in ERROR_KEYS or key.startswith(("relative_max_", "delta_e_max_"))):
                    row[key] = float(row[key]) + float(value)
            row["seconds_single"] = float(ss["seconds_c"])
            row["seconds_multiple"] = (float(ms["seconds_c"]) + float(ms["seconds_tables"])) * scale
            row["seconds_c"] = row["seconds_single"] + row["seconds_multiple"]
            row["multiple_scattering_error"] = {key: float(ms[key]) for key in ms if key in ERROR_KEYS
                                                or key.startswith(("relative_max_", "delta_e_max_"))}
            out.append(row)
    return out


def choose_sky_quality(tolerance, *, metric="relative_max", situation=None, max_delta_e=MAX_DELTA_E,
                       measured=None, cost=None, measured_multiple_scattering=None):
    """The cheapest measured sky settings whose measured error is ≤ ``tolerance``.

    ``metric``: "relative_max" (relative luminance error, max over directions and the
    three sun situations), "relative_mean", "delta_e_max" or "delta_e_mean" (CIEDE2000 of
    the display image); see :mod:`kernels.quality_model`.  ``measured``: rows of the
    table (default: kernels/data/measured_sky_errors.toml, written by
    ``bench/tradeoffs.py --write-model``).  ``situation``: None (the worst of the measured
    situations) or one of them ("sunset", "midday", "twilight"; metrics "relative_max" and
    "delta_e_max" only): a scene whose sun is high can then use cheaper settings than the
    twilight, whose Earth shadow needs the fine table.  ``max_delta_e``: the settings must
    also keep the display image's CIEDE2000 max within this (default 1, a just-noticeable
    difference; None: no colour condition) — the luminance error alone is blind to colour:
    4 wavelengths give a midday sky within 5 % in luminance but ΔE00 ≈ 8.  Cost is the
    measured C bake time, or ``cost(row)`` (seconds) when given: a time-lapse weighs it by the
    bakes each row's accuracy needs (``kernels.sky_reuse.choose_settings``).
    ``measured_multiple_scattering``: the multiple-scattering rows (default: the table's
    ``[[multiple_scattering]]``); the candidates are every pair of a single-scattering row
    and a multiple-scattering row (:func:`combined_rows`), so off / fast / accurate and the
    order count are knobs like the others.  Returns {"wavelengths", "view_steps", "table",
    "table_zenith", "table_azimuth", "multiple_scattering", "orders", "expected_error",
    "multiple_scattering_error", "seconds"}; the choice is the minimum over a set that only
    grows with the tolerance, so a looser tolerance never costs more.
    """
    metrics = ("relative_max", "relative_mean", "delta_e_max", "delta_e_mean")
    if metric not in metrics:
        raise ValueError(f"metric: expected one of {metrics}, got {metric!r}")
    if isinstance(tolerance, bool):
        raise ValueError(f"tolerance: expected a number, got {tolerance!r}")
    tol = float(tolerance)
    if not math.isfinite(tol) or tol <= 0:
        raise ValueError(f"tolerance: must be finite and > 0, got {tolerance!r}")
    rows = quality_model.load_measured_sky_errors() if measured is None else list(measured)
    if measured_multiple_scattering is None:
        measured_multiple_scattering = quality_model.load_measured_multiple_scattering_errors()
    rows = combined_rows(rows, measured_multiple_scattering)
    if situation is not None:
        key = f"{metric}_{situation}"
        if metric not in ("relative_max", "delta_e_max") or key not in rows[0]:
            raise ValueError(f"situation: no measured column '{key}' (situations are measured for "
                             f"relative_max and delta_e_max: sunset, midday, twilight)")
        metric = key
    colour_key = "delta_e_max" if situation is None else f"delta_e_max_{situation}"
    if max_delta_e is not None:
        limit = float(max_delta_e)
        if not math.isfinite(limit) or limit <= 0:
            raise ValueError(f"max_delta_e: must be finite and > 0 (or None), got {max_delta_e!r}")
    feasible = [row for row in rows if float(row[metric]) <= tol
                and (max_delta_e is None or float(row[colour_key]) <= limit)]
    if not feasible:
        best = min(float(row[metric]) for row in rows)
        raise ValueError(f"tolerance: no measured setting reaches {metric} <= {tol:g}"
                         + ("" if max_delta_e is None else f" with {colour_key} <= {max_delta_e:g}")
                         + f"; the best measured {metric} is {best:g}")
    # Ties in time go to the more accurate row, then the smaller settings (deterministic).
    seconds = (lambda r: float(r["seconds_c"])) if cost is None else cost
    row = min(feasible, key=lambda r: (seconds(r), float(r[metric]), int(r["wavelengths"]),
                                       int(r["view_steps"]), r["table"], r["multiple_scattering"], r["orders"]))
    settings = quality_model.SkySettings(int(row["wavelengths"]), int(row["view_steps"]), row["table"],
                                         row["multiple_scattering"], int(row["orders"]))
    choice = settings.as_dict()
    choice["expected_error"] = float(row[metric])
    choice["multiple_scattering_error"] = float(row["multiple_scattering_error"][metric])
    choice["seconds"] = float(row["seconds_c"])
    if cost is not None:
        choice["cost_seconds"] = float(seconds(row))
    return choice
