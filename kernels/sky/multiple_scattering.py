"""Multiple scattering of the sky: the method, its tables (cached) and the view-ray gather.

Methods (``multiple_scattering=`` of :func:`kernels.sky.spectral_radiance` and
:func:`kernels.sky.bake_equirect`):

* ``"off"``: single scattering only (the sky of :mod:`kernels.sky.single_scattering`,
  bit for bit);
* ``"accurate"``: scattering orders on our 4D grid (:mod:`kernels.sky.ms_accurate`);
* ``"fast"``: Hillaire 2020's Ψ_ms LUT (:mod:`kernels.sky.ms_fast`).

Both methods precompute tables per atmosphere and wavelength set — independent of the
sun and of the observer — cached by content hash in memory and, when a ``cache_dir`` is
given, on disk (:mod:`kernels.sky.ms_cache`).  A view ray gets its multiple scattering
by one transport through the tables (:func:`gather`): the integral of T·J_ms along the
ray plus, where it reaches the ground, T·(α/π)·E_sky(μ_s), E_sky the ground's irradiance
by the sky (all orders ≥ 1).  The single-scattering march adds the direct sun (its
in-scattering and its ground reflection) as before, so the sun lamp is unchanged.

For reuse (e.g. aerial perspective): :func:`scattering_density` gives J_ms at any points
and directions, :func:`gather` the multiply-scattered radiance of any rays.
"""
import dataclasses
import math

import numpy as np

from .. import limits, pages
from . import geometry, ms_accurate, ms_cache, ms_fast, ms_grid, ms_native, ms_transport

METHODS = ("off", "fast", "accurate")
# The method of ``multiple_scattering=None``: the default quality level's
# (presets/quality/preview.toml and final.toml: accurate).
DEFAULT_METHOD = "accurate"
DEFAULT_GATHER_STEPS = 16            # per monotone piece of a view ray
# The bake gathers on its own 2D table, (sky rows, ground rows) × azimuth columns, whatever
# the single-scattering table: multiple scattering varies slowly with direction, so it needs
# about a quarter of the day-time table's rays (measured in docs/NUMERICS.md).  Its columns
# are the accurate tables' own azimuth nodes (None: ``table_size.azimuth`` of them), on whose
# kinks the linear lookup bends: 16 columns over 17 nodes left a 3° sunset's horizon 2.4 %
# off, 17 columns 1.9 % (33: the same; bench/sky_ms.py --grid).  Rows: 32 + 6 move the
# worst pixel by ≤ 0.1 % against 48 + 8 (1.81 / 0.92 / 1.57 % against 1.79 / 0.87 / 1.47 % at
# sunset / midday / twilight) for two thirds of the gather's march.
DEFAULT_GATHER_ROWS = (32, 6)
DEFAULT_GATHER_TABLE = None
# Seconds per term (a ray × combo × step × corner × species × wavelength multiply-add of the
# table march), measured with bench/sky_ms.py --speed on the 2-core machine.
SECONDS_PER_TERM = {"c": 1e-9, "numpy": 2e-8}
# The keys of the tables this process computed (found in no cache), in order: how a caller
# tells that the tables it shipped were read, not computed again (the cluster's tasks).
COMPUTED = []


@dataclasses.dataclass(frozen=True)
class Settings:
    """How the sky's multiple scattering is computed (see the module docstring)."""

    method: str = "accurate"
    table_size: ms_grid.TableSize = ms_grid.TableSize()
    max_order: int = ms_accurate.DEFAULT_MAX_ORDER
    tolerance: float = ms_accurate.DEFAULT_TOLERANCE
    tail: bool = True
    fast_size: tuple = ms_fast.DEFAULT_LUT_SIZE
    gather_steps: int = DEFAULT_GATHER_STEPS
    gather_table: tuple = DEFAULT_GATHER_TABLE

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"multiple_scattering: expected one of {list(METHODS)}, got {self.method!r}")
        if not isinstance(self.table_size, ms_grid.TableSize):
            raise ValueError(f"multiple_scattering.table_size: expected a TableSize, got {self.table_size!r}")
        if self.gather_table is None:
            object.__setattr__(self, "gather_table", (DEFAULT_GATHER_ROWS, int(self.table_size.azimuth)))
        for name, low in (("max_order", 2), ("gather_steps", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise ValueError(f"multiple_scattering.{name}: expected an integer >= {low}, got {value!r}")
        if isinstance(self.tolerance, bool) or not (math.isfinite(float(self.tolerance)) and self.tolerance >= 0):
            raise ValueError(f"multiple_scattering.tolerance: expected a finite number >= 0, got {self.tolerance!r}")
        if len(self.fast_size) != 2 or any(int(v) != v or v < 2 for v in self.fast_size):
            raise ValueError(f"multiple_scattering.fast_size: expected two integers >= 2, got {self.fast_size!r}")
        try:
            (sky_rows, ground_rows), columns = self.gather_table
            valid = all(int(v) == v and v >= 2 for v in (sky_rows, ground_rows, columns))
        except (TypeError, ValueError):
            valid = False
        if not valid:
            raise ValueError(f"multiple_scattering.gather_table: expected ((sky rows, ground rows), columns), "
                             f"integers >= 2, got {self.gather_table!r}")

    def as_dict(self):
        out = {"method": self.method, "gather_steps": int(self.gather_steps),
               "gather_table": [[int(v) for v in self.gather_table[0]], int(self.gather_table[1])]}
        if self.method == "accurate":
            out.update({"table_size": self.table_size.as_dict(), "max_order": int(self.max_order),
                        "tolerance": float(self.tolerance), "tail": bool(self.tail)})
        elif self.method == "fast":
            out["fast_size"] = [int(v) for v in self.fast_size]
        return out

    def table_key(self):
        """The part of the settings the tables depend on (not the gather)."""
        out = self.as_dict()
        out.pop("gather_steps")
        out.pop("gather_table")
        return out


def settings_from(value):
    """A :class:`Settings` from None / "off" / "fast" / "accurate" / a Settings / a dict of fields."""
    if value is None:
        return Settings(method=DEFAULT_METHOD)
    if isinstance(value, Settings):
        return value
    if isinstance(value, str):
        return Settings(method=value)
    if isinstance(value, dict):
        fields = dict(value)
        unknown = set(fields) - {f.name for f in dataclasses.fields(Settings)}
        if unknown:
            raise ValueError(f"multiple_scattering: unknown field(s) {sorted(unknown)}")
        if isinstance(fields.get("table_size"), dict):
            fields["table_size"] = ms_grid.TableSize(**fields["table_size"])
        if "fast_size" in fields:
            fields["fast_size"] = tuple(fields["fast_size"])
        if "gather_table" in fields:
            (a, b), c = fields["gather_table"]
            fields["gather_table"] = ((a, b), c)
        return Settings(**fields)
    raise ValueError(f"multiple_scattering: expected 'off', 'fast', 'accurate' or settings, got {value!r}")


def _transport(backend):
    module = ms_native.ms_module(backend)
    if module is None:
        return ms_transport.transport_numpy, "numpy"

    def transport(*args, **kwargs):
        return ms_native.transport_c(*args, module=module, **kwargs)

    return transport, "c"


def estimate(optics, settings, backend):
    """The :class:`kernels.limits.Estimate` (seconds, bytes) of computing the tables of ``settings``."""
    w, species = optics.wavelengths_nm.size, max(1, optics.scattering_species.size)
    if settings.method == "accurate":
        size = settings.table_size
        table = species * size.altitudes * size.sun_zenith * size.view_zenith * size.azimuth * w
        field = size.altitudes * 2 * size.quadrature * size.sun_zenith * size.azimuth * w
        terms = settings.max_order * field * 2 * size.steps * species * 17
        default = ms_grid.TableSize()
        counts = {"multiple_scattering.table_size": (table, 2 * w * default.altitudes * default.sun_zenith
                                                     * default.view_zenith * default.azimuth),
                  "multiple_scattering.max_order": (settings.max_order, ms_accurate.DEFAULT_MAX_ORDER),
                  "wavelengths": (w, limits.default("wavelengths"))}
        return limits.Estimate("multiple-scattering tables", terms * SECONDS_PER_TERM[backend],
                               8.0 * (4 * table + 3 * field), counts)
    n_h, n_m = settings.fast_size
    field = n_h * 2 * ms_fast.DEFAULT_DIRECTIONS * n_m * ms_fast.DEFAULT_AZIMUTHS * w
    counts = {"multiple_scattering.fast_size": (n_h * n_m, 32 * 32), "wavelengths": (w, limits.default("wavelengths"))}
    return limits.Estimate("multiple-scattering tables", field * 2 * ms_fast.DEFAULT_STEPS * 4 * SECONDS_PER_TERM[backend],
                           8.0 * 3 * field, counts)


def tables(optics, settings, lut, *, backend="auto", cache_dir=None, progress=None,
           time_limit_s=limits.DEFAULT_TIME_LIMIT_S, memory_limit_bytes=None):
    """The (cached) tables of ``settings.method`` for ``optics``: AccurateTables, FastTables or None.

    ``lut``: the sun's ColumnLUT (kernels.sky.optical_depth.column_lut) the first order uses;
    ``cache_dir``: a folder for the on-disk cache (None: memory only); ``progress(message)``
    is called as orders complete.  Tables not yet cached are estimated first and refused
    over ``time_limit_s`` or ``memory_limit_bytes`` (:class:`kernels.limits.TooMuchWork`).
    """
    settings = settings_from(settings)
    if settings.method == "off":
        return None
    transport, used = _transport(backend)
    key = _table_key(optics, settings, lut, used)
    cached = ms_cache.memory_get(key)
    if cached is not None:
        return cached
    arrays = ms_cache.read(cache_dir, key) if cache_dir else None
    result = _from_arrays(settings, optics, arrays) if arrays is not None else None
    if result is None:
        estimate(optics, settings, used).check(time_limit_s=time_limit_s, memory_limit_bytes=memory_limit_bytes)
        with pages.small_pages():          # tens of MB of temporaries per order (kernels.pages)
            if settings.method == "accurate":
                report = (lambda order: progress(f"multiple scattering: order {order}")) if progress else None
                result = ms_accurate.compute(optics, lut, transport, settings.table_size, settings.max_order,
                                             settings.tolerance, settings.tail, report)
            else:
                result = ms_fast.compute(optics, lut, transport, settings.fast_size)
        COMPUTED.append(key)
        if cache_dir:
            ms_cache.write(cache_dir, key, _to_arrays(result))
    ms_cache.memory_put(key, result)
    return result


def table_key(optics, settings, lut, backend="auto"):
    """The content hash under which :func:`tables` caches the tables of ``settings`` for ``optics``
    and the sun's ``lut`` (None for "off"); on disk they are ``ms_cache.path_for(cache_dir, key)``."""
    settings = settings_from(settings)
    if settings.method == "off":
        return None
    return _table_key(optics, settings, lut, _transport(backend)[1])


def _table_key(optics, settings, lut, used):
    return ms_cache.content_key(optics, settings.table_key(),
                                extra=(list(lut.shape), float(lut.table.sum()), used, ms_grid.signature()))


def _to_arrays(result):
    if isinstance(result, ms_accurate.AccurateTables):
        return {"scattering_ms": result.scattering_ms, "log_scale": result.log_scale,
                "ground_irradiance": result.ground_irradiance,
                "order_norms": result.order_norms, "ground_norms": result.ground_norms,
                "orders": np.array(result.orders), "wavelengths_nm": result.wavelengths_nm}
    return {"psi": result.psi, "f_ms": result.f_ms, "ground_nodes_rad": result.ground_nodes_rad,
            "ground_irradiance": result.ground_irradiance, "wavelengths_nm": result.wavelengths_nm}


def _from_arrays(settings, optics, arrays):
    """Tables from verified cache arrays, or None if their shapes do not fit the settings."""
    try:
        if not np.array_equal(arrays["wavelengths_nm"], optics.wavelengths_nm):
            return None
        if settings.method == "accurate":
            grid = ms_grid.make_grid(optics.planet_radius_m, optics.top_radius_m, settings.table_size)
            size = settings.table_size
            shape = (optics.scattering_species.size, size.altitudes, size.view_zenith, size.azimuth,
                     size.sun_zenith, optics.wavelengths_nm.size)
            if arrays["scattering_ms"].shape != shape:
                return None
            if arrays["log_scale"].shape != (size.altitudes, size.sun_zenith):
                return None
            return ms_accurate.AccurateTables(grid, arrays["wavelengths_nm"], arrays["scattering_ms"],
                                              arrays["log_scale"], arrays["ground_irradiance"], arrays["order_norms"],
                                              arrays["ground_norms"], int(arrays["orders"]))
        if arrays["psi"].shape[:2] != tuple(settings.fast_size):
            return None
        return ms_fast.FastTables(arrays["wavelengths_nm"], arrays["psi"], arrays["f_ms"],
                                  arrays["ground_nodes_rad"], arrays["ground_irradiance"])
    except KeyError:
        return None


def gather_source(result, optics, include_ground=True):
    """The transport source of the view rays' gather (ground term 0 unless ``include_ground``)."""
    if isinstance(result, ms_accurate.AccurateTables):
        source = ms_accurate.gather_source(result, optics)
    else:
        source = ms_fast.gather_source(result, optics)
    if not include_ground:
        source.ground_albedo = np.zeros_like(source.ground_albedo)
    return source


def gather(result, optics, observer_radius_m, view_mu, hits_ground, cos_phi, sun_mu,
           steps=DEFAULT_GATHER_STEPS, backend="auto", include_ground=True):
    """Multiply-scattered radiance (V, A, W) in W·m⁻²·sr⁻¹·nm⁻¹ of view rays from one observer.

    Rays (μ (V,), ground flags (V,)) from radius ``observer_radius_m``, each with the
    cosines of its azimuths from the sun's vertical plane ``cos_phi`` (V, A); the sun's
    cosine at the observer ``sun_mu``.  ``include_ground`` False leaves out the ground's
    reflection of the sky (rays below the horizon then carry only the air's light).
    """
    transport, _ = _transport(backend)
    view_mu = np.asarray(view_mu, dtype=np.float64)
    radiance = transport(optics, np.full(view_mu.size, float(observer_radius_m)), view_mu, hits_ground,
                         [float(sun_mu)], cos_phi, gather_source(result, optics, include_ground), int(steps))
    return radiance[:, 0]


def gather_directions(result, optics, directions, sun_dir, observer_radius_m, steps=DEFAULT_GATHER_STEPS,
                      backend="auto", include_ground=True):
    """Multiply-scattered radiance (N, W) of unit view directions (N, 3), +Z up at the observer."""
    mu = directions[:, 2]
    hits = mu < geometry.horizon_mu(observer_radius_m, optics.planet_radius_m)
    cos_phi = ms_grid.cos_azimuth(mu, float(sun_dir[2]), np.clip(directions @ sun_dir, -1.0, 1.0))
    return gather(result, optics, observer_radius_m, mu, hits, cos_phi[:, None], sun_dir[2], steps, backend,
                  include_ground)[:, 0]


def scattering_density(result, optics, radius_m, mu, mu_s, cos_phi):
    """J_ms (…, W) in W·m⁻³·sr⁻¹·nm⁻¹: multiply-scattered light scattered toward −ω per metre.

    At points of radius ``radius_m`` looking along ω (cos zenith ``mu``, azimuth from the
    sun's vertical plane ``cos_phi``) with the sun at cos zenith ``mu_s``; NumPy.
    """
    radius = np.asarray(radius_m, dtype=np.float64)
    mu, mu_s, cos_phi = np.broadcast_arrays(np.asarray(mu, float), np.asarray(mu_s, float),
                                            np.asarray(cos_phi, float))
    radius = np.broadcast_to(radius, mu.shape)
    rho = optics.densities(radius - optics.planet_radius_m)
    betas = optics.scattering_per_m
    total = 0.0
    if isinstance(result, ms_accurate.AccurateTables):
        located = ms_grid.locate(result.grid, radius, mu, mu_s, cos_phi)
        for s, k in enumerate(optics.scattering_species):
            total = total + rho[k][..., None] * betas[s] * ms_grid.interpolate(result.scattering_ms[s], located)
        return total * ms_grid.interpolate_scale(result.log_scale, located)[..., None]
    psi = ms_transport.psi_lookup(result.psi, optics.top_radius_m - optics.planet_radius_m,
                                  radius - optics.planet_radius_m, mu_s)
    for s, k in enumerate(optics.scattering_species):
        total = total + rho[k][..., None] * betas[s] * psi
    return total


def sky_table_rgb(result, optics, observer_radius_m, sun_dir, sky_rows, ground_rows, azimuth_columns, rgb_matrix,
                  settings, backend="auto"):
    """Multiply-scattered RGB radiance (V, A, 3) on the bake's 2D sky table (kernels.sky.table).

    The gather runs on its own table ``settings.gather_table`` (same crowding, both parts
    ending on the ground horizon) and is interpolated linearly onto the bake's table in
    the grid coordinates u of :func:`kernels.sky.table.zenith_grid` and in azimuth:
    multiple scattering varies slowly with direction, so this costs a fraction of the
    single-scattering march, whatever the bake's table.
    """
    from . import table

    (gather_sky, gather_ground), gather_columns = settings.gather_table
    coarse = (int(gather_sky), int(gather_ground), int(gather_columns))
    theta, hits, _ = table.zenith_grid(observer_radius_m, optics.planet_radius_m, coarse[0], coarse[1])
    phi = table.azimuth_grid(coarse[2])
    cos_phi = np.broadcast_to(np.cos(phi), (theta.size, phi.size))
    radiance = gather(result, optics, observer_radius_m, np.cos(theta), hits, cos_phi, float(sun_dir[2]),
                      settings.gather_steps, backend)
    rgb = radiance @ np.asarray(rgb_matrix).T                                       # (V_c, A_c, 3)
    rows = np.concatenate([_positions(sky_rows, coarse[0]), coarse[0] + _positions(ground_rows, coarse[1])])
    limits = np.concatenate([np.full(sky_rows, coarse[0] - 2), np.full(ground_rows, coarse[0] + coarse[1] - 2)])
    i0 = np.minimum(np.floor(rows).astype(np.intp), limits)
    wi = (rows - i0)[:, None, None]
    by_row = rgb[i0] * (1.0 - wi) + rgb[i0 + 1] * wi                                # (V, A_c, 3)
    columns = _positions(azimuth_columns, coarse[2])
    j0 = np.minimum(np.floor(columns).astype(np.intp), coarse[2] - 2)
    wj = (columns - j0)[None, :, None]
    return by_row[:, j0] * (1.0 - wj) + by_row[:, j0 + 1] * wj


def _positions(fine, coarse):
    """Fractional index on ``coarse`` uniform nodes of each of ``fine`` uniform nodes over [0, 1]."""
    return np.linspace(0.0, 1.0, int(fine)) * (int(coarse) - 1)
