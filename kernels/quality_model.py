"""The speed ↔ accuracy error model: how sky and cloud errors are measured, and the
measured sky error table that :func:`kernels.scene_needs.choose_sky_quality` reads.

Everything here is shared by ``bench/tradeoffs.py`` (which measures) and the tests
(which re-measure), so both use exactly the same metrics:

Sky
  * **relative radiance error**: |Y − Y_ref| / max(Y_ref, floor) per direction, Y the
    CIE 1931 luminance weighting of the RGB radiance (W·m⁻²·sr⁻¹, no 683 factor, see
    :mod:`kernels.colour_space`); ``floor`` = ``RELATIVE_FLOOR`` (1 %) × the mean reference
    Y.  Why a floor: the Earth's shadow makes parts of a twilight sky exactly black, and
    below 1 % of the mean a pixel is displayed at under 0.2 % of white with the exposure
    below (7.5 stops under middle grey), where an absolute error is what one sees.
  * **CIEDE2000** (Sharma, Wu & Dalal 2005, eqs. 1–22, via colour-science) of the
    *display image*: the linear Rec.709 radiance times a fixed exposure (the one that puts
    the reference's solid-angle-sampled mean luminance at middle grey 0.18), tone mapped
    per channel with Reinhard et al. 2002's global operator x/(1 + x) (eq. 3), read as
    linear Rec.709 with a D65 white → CIE XYZ → CIE L*a*b* (D65).  No sRGB encoding: Lab
    already models lightness perception (L* is a cube root).
  * directions: pixel centres of a 512×256 equirect (so texture interpolation is not
    mixed in), drawn by :func:`reference_pixels`; texture-size errors use
    :func:`sample_equirect_bilinear` at arbitrary directions (Cycles' Linear
    interpolation of an Environment Texture).

Clouds
  * σt RMS at world points: trilinear samples of a baked grid (:func:`dense_grid` then
    :func:`sample_trilinear`, voxel ijk at world ijk·Δ as Cycles reads OpenVDB) against
    the finest grid at the same points;
  * transmittance along rays: T = exp(−∫σt dt) (Beer–Lambert) with the integral taken by
    the midpoint rule at a step of half the finest voxel (:func:`ray_transmittance`).

Why one file: bench/tradeoffs.py measures with these metrics and the tests re-measure
with them; one module keeps the two from drifting apart.
"""
import dataclasses
import datetime
import math
import os
import tomllib

import numpy as np

from . import colour_space, common

MEASURED_SKY_ERRORS_PATH = os.path.join(common.DATA_DIR, "measured_sky_errors.toml")

MIDDLE_GREY = 0.18
RELATIVE_FLOOR = 0.01             # of the mean reference luminance (see above)
REFERENCE_WAVELENGTH_COUNT = 96     # 5 nm over 360–830 nm
REFERENCE_VIEW_STEPS = 256
REFERENCE_SUN_STEPS = 128
ERROR_IMAGE_SIZE = (512, 256)       # equirect whose pixel centres are the error directions
MAX_REFERENCE_PIXELS = 8192

# Named 2D sky-table sizes: (sky rows, ground rows), azimuth columns (kernels.sky.table).
TABLE_SIZES = {
    "coarse": ((24, 4), 8),
    "small": ((48, 8), 16),
    "default": ((96, 16), 32),
    "fine": ((192, 32), 64),
    # Twilight's Earth-shadow edge needs it below ~1 % (measured −4°: fine 1.9 %, finest
    # 0.85 % at 32 wavelengths / 32 steps); about 2–4× the march of "fine".
    "finest": ((384, 64), 128),
}


# ----- sky settings ---------------------------------------------------------------------
MULTIPLE_SCATTERING_METHODS = ("off", "fast", "accurate")
DEFAULT_ORDERS = 6                  # kernels.sky.ms_accurate.DEFAULT_MAX_ORDER


@dataclasses.dataclass(frozen=True)
class SkySettings:
    """The knobs of a spectral sky bake that trade time for accuracy.

    ``wavelengths``, ``view_steps`` and ``table`` set the single-scattering march and its 2D
    table; ``multiple_scattering`` ("off", "fast", "accurate") and ``orders`` (the highest
    scattering order of "accurate") the multiple scattering (kernels.sky.multiple_scattering).
    """

    wavelengths: int = 32
    view_steps: int = 32
    table: str = "default"
    multiple_scattering: str = "accurate"
    orders: int = DEFAULT_ORDERS

    def __post_init__(self):
        object.__setattr__(self, "wavelengths", common.integer(self.wavelengths, "wavelengths", 2))
        object.__setattr__(self, "view_steps", common.integer(self.view_steps, "view_steps", 1))
        common.choice(self.table, "table", sorted(TABLE_SIZES))
        common.choice(self.multiple_scattering, "multiple_scattering", MULTIPLE_SCATTERING_METHODS)
        object.__setattr__(self, "orders", common.integer(self.orders, "orders", 2, 64))

    def multiple_scattering_settings(self):
        """The :class:`kernels.sky.multiple_scattering.Settings` of these knobs."""
        from .sky import multiple_scattering

        return multiple_scattering.Settings(self.multiple_scattering, max_order=int(self.orders))

    def bake_arguments(self):
        """Keyword arguments of :func:`kernels.sky.bake_equirect` for these settings."""
        zenith, azimuth = TABLE_SIZES[self.table]
        return {"wavelengths": np.linspace(360.0, 830.0, int(self.wavelengths)),
                "view_steps": int(self.view_steps), "table_zenith": zenith, "table_azimuth": azimuth,
                "multiple_scattering": self.multiple_scattering_settings()}

    def as_dict(self):
        zenith, azimuth = TABLE_SIZES[self.table]
        return {"wavelengths": int(self.wavelengths), "view_steps": int(self.view_steps),
                "table": self.table, "table_zenith": list(zenith), "table_azimuth": int(azimuth),
                "multiple_scattering": self.multiple_scattering, "orders": int(self.orders)}


# ----- the situations measured ---------------------------------------------------------
def situation_sky(sky):
    """(atmosphere, [(name, sun elevation °, sun azimuth °), ...]) from a description of the
    measured sky: a mapping with ``atmosphere`` (preset name), ``density_multipliers``,
    ``ground_albedo`` and ``situations`` ([name, elevation_deg, azimuth_deg] triples)."""
    from . import atmosphere as atmosphere_module

    model = atmosphere_module.load_preset(common.string(sky.get("atmosphere"), "sky.atmosphere"))
    model = model.with_density_multipliers(dict(sky.get("density_multipliers", {})))
    model = model.with_ground_albedo(sky.get("ground_albedo", model.ground_albedo))
    situations = []
    for index, item in enumerate(sky.get("situations", ())):
        field = f"sky.situations[{index}]"
        if not isinstance(item, (list, tuple)) or len(item) != 3:
            raise ValueError(f"{field}: expected [name, sun elevation deg, sun azimuth deg], got {item!r}")
        situations.append((common.string(item[0], field + ".name"),
                           common.number(item[1], field + ".elevation_deg", -90.0, 90.0),
                           common.number(item[2], field + ".azimuth_deg")))
    if not situations:
        raise ValueError("sky.situations: expected at least one situation")
    return model, situations


def measurement_situations(path=None):
    """(atmosphere, [(name, sun elevation °, sun azimuth °), ...]) that the error model was
    measured in: the ``[meta.sky]`` the bench recorded in the measured table (the default
    scene's sky with its sunset sun, a 60° midday and a −4° civil twilight)."""
    meta = _load_table(path).get("meta", {})
    if not isinstance(meta.get("sky"), dict):
        raise ValueError(f"{path or MEASURED_SKY_ERRORS_PATH}: meta.sky: missing (re-run "
                         f"`.venv/bin/python bench/tradeoffs.py --write-model`)")
    return situation_sky(meta["sky"])


# ----- directions and the converged reference -------------------------------------------
def reference_pixels(count, sun_dir, seed=0, width=ERROR_IMAGE_SIZE[0], height=ERROR_IMAGE_SIZE[1]):
    """(rows, cols) of ``count`` upper-hemisphere pixels of a width×height equirect.

    Drawn as one fixed stream of ``MAX_REFERENCE_PIXELS`` so that the first k pixels of a
    draw are the same for every count ≥ k (a test's small sample is a subset of the
    bench's): every 10th is on the horizon row (where the sky changes fastest), every
    10th (offset 1) within 15° of the sun (the aerosol forward peak; the sun's elevation
    is raised to 1° if it is set), the rest uniform in solid angle.
    """
    if int(count) != count or not 1 <= count <= MAX_REFERENCE_PIXELS:
        raise ValueError(f"count: expected an integer in [1, {MAX_REFERENCE_PIXELS}], got {count!r}")
    from .sky import geometry

    rng = np.random.default_rng(seed)
    n = MAX_REFERENCE_PIXELS
    cos_theta = rng.uniform(0.0, 1.0, n)                 # uniform in solid angle
    phi = rng.uniform(-np.pi, np.pi, n)
    dirs = np.stack([np.sqrt(1 - cos_theta ** 2) * np.cos(phi), np.sqrt(1 - cos_theta ** 2) * np.sin(phi),
                     cos_theta], axis=-1)
    sun = geometry.check_unit_vector(sun_dir, "sun_dir")
    elevation, azimuth = geometry.sun_angles_deg(sun)
    near = geometry.sun_direction(max(elevation, 1.0), azimuth)
    offsets = rng.normal(size=(n, 3)) * math.radians(15.0) / 2.0
    near_dirs = near[None, :] + offsets - (offsets @ near)[:, None] * near[None, :]
    near_dirs[:, 2] = np.abs(near_dirs[:, 2])
    index = np.arange(n)
    dirs = np.where((index % 10 == 1)[:, None], near_dirs, dirs)
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    u, v = geometry.direction_to_equirect_uv(dirs)
    cols = np.clip((np.asarray(u) * width).astype(np.intp), 0, width - 1)
    rows = np.clip(((1.0 - np.asarray(v)) * height).astype(np.intp), 0, height // 2 - 1)
    rows = np.where(index % 10 == 0, height // 2 - 1, rows)
    return rows[:count], cols[:count]


def pixel_directions(rows, cols, width=ERROR_IMAGE_SIZE[0], height=ERROR_IMAGE_SIZE[1]):
    """Unit directions (N, 3) of equirect pixel centres."""
    from .sky import geometry

    return geometry.equirect_directions(width, height)[rows, cols]


def reference_sky_rgb(atmosphere, sun_dir, directions, altitude_m=0.0, working_space="Linear Rec.709"):
    """Converged single-scattering RGB radiance (N, 3) W·m⁻²·sr⁻¹ at ``directions``.

    The reference of the single-scattering knobs (wavelengths, view steps, table), which
    are measured with multiple scattering off; the multiple-scattering knobs are measured
    against a converged accurate bake instead (bench/tradeoffs_ms.py).

    A direct march of each direction (no 2D table), 256 view steps, the sun's optical
    depth integrated directly at every sample with 128 steps (no LUT), 96 wavelengths, the
    NumPy path.  The bench measures this to be converged: the same with 512 / 256 steps
    differs by under 1e-4 relative (docs/TRADEOFFS.md).
    """
    from .sky import spectral_radiance

    wavelengths = np.linspace(360.0, 830.0, REFERENCE_WAVELENGTH_COUNT)
    radiance = spectral_radiance(atmosphere, wavelengths, directions, sun_dir, altitude_m,
                                 view_steps=REFERENCE_VIEW_STEPS, sun_transmittance="direct",
                                 sun_steps=REFERENCE_SUN_STEPS, backend="numpy", multiple_scattering="off")
    return radiance @ colour_space.spectral_to_rgb_matrix(wavelengths, working_space).T


# ----- sky metrics ----------------------------------------------------------------------
def display_exposure(reference_rgb, working_space="Linear Rec.709"):
    """The fixed exposure that puts the reference's mean luminance at middle grey 0.18."""
    luminance = np.asarray(reference_rgb, dtype=np.float64) @ colour_space.luminance_weights(working_space)
    mean = float(luminance.mean())
    if not mean > 0:
        raise ValueError("reference_rgb: mean luminance must be > 0 to set an exposure")
    return MIDDLE_GREY / mean


def tone_map(rgb, exposure):
    """Display values in [0, 1): Reinhard et al. 2002 eq. 3, x/(1 + x), per channel of exposure·RGB."""
    exposed = np.maximum(np.asarray(rgb, dtype=np.float64) * float(exposure), 0.0)
    # 1 − 1/(1 + x) equals x/(1 + x) but stays monotone in floating point for huge x.
    return 1.0 - 1.0 / (1.0 + exposed)


def display_lab(rgb, exposure):
    """CIE L*a*b* (D65) of the display image of linear Rec.709 radiance ``rgb`` (…, 3)."""
    import colour

    display = tone_map(rgb, exposure)
    xyz = colour.RGB_to_XYZ(display, colour.RGB_COLOURSPACES["ITU-R BT.709"], apply_cctf_decoding=False)
    return colour.XYZ_to_Lab(xyz, colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"])


def relative_luminance_error(rgb, reference_rgb, working_space="Linear Rec.709"):
    """|Y − Y_ref| / max(Y_ref, RELATIVE_FLOOR·mean Y_ref) per direction."""
    weights = colour_space.luminance_weights(working_space)
    got = np.asarray(rgb, dtype=np.float64) @ weights
    ref = np.asarray(reference_rgb, dtype=np.float64) @ weights
    floor = RELATIVE_FLOOR * max(float(ref.mean()), 1e-300)
    return np.abs(got - ref) / np.maximum(ref, floor)


def sky_errors(rgb, reference_rgb, exposure):
    """Error summary of RGB radiance against the reference at the same directions."""
    import colour

    relative = relative_luminance_error(rgb, reference_rgb)
    delta_e = colour.delta_E(display_lab(rgb, exposure), display_lab(reference_rgb, exposure),
                             method="CIE 2000")
    return {"relative_mean": float(relative.mean()), "relative_p99": float(np.percentile(relative, 99)),
            "relative_max": float(relative.max()), "delta_e_mean": float(np.mean(delta_e)),
            "delta_e_max": float(np.max(delta_e))}


def sample_equirect_bilinear(image, directions):
    """Bilinear samples (N, C) of an equirect image (H, W, C), row 0 = zenith, at unit directions.

    Texel (row, col) has its centre at u = (col + ½)/W, v = 1 − (row + ½)/H (Cycles'
    ``direction_to_equirectangular``); u wraps around, v clamps at the poles, as Cycles'
    Linear interpolation of an Environment Texture does.
    """
    from .sky import geometry

    image = np.asarray(image)
    height, width = image.shape[:2]
    u, v = geometry.direction_to_equirect_uv(np.asarray(directions, dtype=np.float64))
    x = np.asarray(u) * width - 0.5
    y = np.clip((1.0 - np.asarray(v)) * height - 0.5, 0.0, height - 1.0)
    x0 = np.floor(x)
    y0 = np.minimum(np.floor(y), height - 2)
    fx = (x - x0)[:, None]
    fy = (y - y0)[:, None]
    c0 = np.mod(x0.astype(np.intp), width)
    c1 = np.mod(c0 + 1, width)
    r0 = y0.astype(np.intp)
    r1 = r0 + 1
    top = image[r0, c0] * (1 - fx) + image[r0, c1] * fx
    bottom = image[r1, c0] * (1 - fx) + image[r1, c1] * fx
    return top * (1 - fy) + bottom * fy


# ----- cloud metrics --------------------------------------------------------------------
@dataclasses.dataclass
class DenseGrid:
    """σt (m⁻¹) of a baked grid as a dense array: ``values[i, j, k]`` at world (ijk + origin)·Δ."""

    values: np.ndarray
    origin_index: np.ndarray
    voxel_size_m: float


def dense_grid(grid, voxel_size_m):
    """A DenseGrid over the active bounding box (padded by one voxel of zeros) of a FloatGrid."""
    if grid.activeVoxelCount() == 0:
        return DenseGrid(np.zeros((2, 2, 2), np.float32), np.zeros(3, np.int64), float(voxel_size_m))
    lo, hi = grid.evalActiveVoxelBoundingBox()
    lo = np.asarray(lo, dtype=np.int64) - 1
    hi = np.asarray(hi, dtype=np.int64) + 1
    shape = tuple(int(v) for v in hi - lo + 1)
    needed = int(np.prod(shape)) * 4
    if needed > 4 << 30:
        raise MemoryError(f"dense copy of the grid needs {needed} bytes (more than 4 GiB)")
    values = np.zeros(shape, dtype=np.float32)
    grid.copyToArray(values, ijk=tuple(int(v) for v in lo))
    return DenseGrid(values, lo, float(voxel_size_m))


def sample_trilinear(dense, points_m):
    """σt at world points (N, 3) m by trilinear interpolation of voxel-centre values (0 outside)."""
    index = np.asarray(points_m, dtype=np.float64) / dense.voxel_size_m - dense.origin_index
    base = np.floor(index).astype(np.int64)
    frac = index - base
    shape = np.array(dense.values.shape)
    result = np.zeros(index.shape[0])
    for corner in range(8):
        offset = np.array([(corner >> 2) & 1, (corner >> 1) & 1, corner & 1])
        ijk = base + offset
        inside = np.all((ijk >= 0) & (ijk < shape), axis=1)
        weight = np.prod(np.where(offset == 1, frac, 1.0 - frac), axis=1)
        values = np.zeros(index.shape[0])
        values[inside] = dense.values[ijk[inside, 0], ijk[inside, 1], ijk[inside, 2]]
        result += weight * values
    return result


def ray_transmittance(dense, origins_m, directions, lengths_m, step_m):
    """T = exp(−∫₀^L σt dt) (Beer–Lambert) per ray by the midpoint rule with step ≈ ``step_m``."""
    origins = np.asarray(origins_m, dtype=np.float64)
    directions = np.asarray(directions, dtype=np.float64)
    lengths = np.asarray(lengths_m, dtype=np.float64)
    steps = max(1, int(math.ceil(float(lengths.max()) / float(step_m))))
    depth = np.zeros(origins.shape[0])
    for i in range(steps):
        t = (i + 0.5) / steps * lengths
        depth += sample_trilinear(dense, origins + directions * t[:, None]) * (lengths / steps)
    return np.exp(-depth)


# ----- the measured sky error table -----------------------------------------------------
def _load_table(path=None):
    path = MEASURED_SKY_ERRORS_PATH if path is None else path
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no measured sky error table; run "
                                f"`.venv/bin/python bench/tradeoffs.py --write-model`")
    with open(path, "rb") as handle:
        return tomllib.load(handle)


def load_measured_sky_errors(path=None):
    """Rows of the measured single-scattering table (list of dicts), each with the settings and
    its errors against the single-scattering reference (``[[setting]]``)."""
    path = MEASURED_SKY_ERRORS_PATH if path is None else path
    rows = _measured_rows(path, "setting", ("wavelengths", "view_steps", "table", "seconds_c", "relative_mean",
                                            "relative_max", "delta_e_mean", "delta_e_max"))
    for row in rows:
        SkySettings(int(row["wavelengths"]), int(row["view_steps"]), row["table"])  # validates
    return rows


def _measured_rows(path, name, required, hint=""):
    """The ``[[name]]`` rows of the measured-errors file at ``path``, each holding ``required``."""
    rows = _load_table(path).get(name)
    if not isinstance(rows, list) or not rows:
        raise ValueError(f"{path}: expected [[{name}]] tables{hint}")
    for index, row in enumerate(rows):
        for key in required:
            if key not in row:
                raise ValueError(f"{path}: {name}[{index}] misses '{key}'")
    return rows


def load_measured_multiple_scattering_errors(path=None):
    """Rows of the measured multiple-scattering table (``[[multiple_scattering]]``): the error
    of each method and order count against the converged accurate solution, relative to
    the total radiance, with its extra bake and table seconds at 32 wavelengths."""
    path = MEASURED_SKY_ERRORS_PATH if path is None else path
    rows = _measured_rows(path, "multiple_scattering",
                          ("multiple_scattering", "orders", "seconds_c", "seconds_tables", "relative_mean",
                           "relative_max", "delta_e_mean", "delta_e_max"),
                          "; run `.venv/bin/python bench/tradeoffs.py --write-model`")
    for index, row in enumerate(rows):
        common.choice(row["multiple_scattering"], f"multiple_scattering[{index}].multiple_scattering",
                      MULTIPLE_SCATTERING_METHODS)
    return rows


def _toml_value(value):
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + "}"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return repr(float(value))


def write_measured_sky_errors(rows, meta, path=None, multiple_scattering_rows=()):
    """Write the table atomically (temp file in the same folder, then os.replace)."""
    path = MEASURED_SKY_ERRORS_PATH if path is None else path
    lines = ["# Measured sky bake errors against a converged reference: written by",
             "# `.venv/bin/python bench/tradeoffs.py --write-model`; read by",
             "# kernels.scene_needs.choose_sky_quality.  Errors are the worst over the situations",
             "# in [meta]; seconds_c is the C bake of a 512x256 equirect (LUT rebuilt).",
             f"# Written {datetime.datetime.now().isoformat(timespec='seconds')}.", "", "[meta]"]
    lines += [f"{key} = {_toml_value(value)}" for key, value in meta.items() if not isinstance(value, dict)]
    for key, table in meta.items():
        if isinstance(table, dict):
            lines += ["", f"[meta.{key}]"] + [f"{k} = {_toml_value(v)}" for k, v in table.items()]
    for row in rows:
        lines += ["", "[[setting]]"] + [f"{key} = {_toml_value(value)}" for key, value in row.items()]
    for row in multiple_scattering_rows:
        lines += ["", "[[multiple_scattering]]"] + [f"{key} = {_toml_value(value)}" for key, value in row.items()]
    return common.write_text_atomic(path, "\n".join(lines) + "\n")
