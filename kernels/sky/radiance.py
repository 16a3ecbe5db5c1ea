"""Public per-direction quantities: spectral radiance and transmittance for arbitrary rays.

``spectral_radiance`` marches each given direction directly (no table); it is the
reference the equirect bake's table interpolation is measured against.
"""
import numpy as np

from . import geometry, native, optical_depth, single_scattering
from .optics import build_optics

DEFAULT_TRANSMITTANCE_STEPS = 256


def check_altitude(altitude_m):
    altitude = float(altitude_m)
    if not np.isfinite(altitude) or altitude < 0:
        raise ValueError(f"altitude_m must be finite and >= 0, got {altitude_m}")
    return altitude


def check_directions(dirs, field="view_dirs"):
    array = np.asarray(dirs, dtype=np.float64)
    if array.ndim == 1:
        array = array[None, :]
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"{field}: expected shape (N, 3), got {np.shape(dirs)}")
    norms = np.linalg.norm(array, axis=1)
    if not np.all(np.isfinite(array)) or np.any(norms < 1e-12):
        raise ValueError(f"{field}: directions must be finite and non-zero")
    return array / norms[:, None]


def _optics(atmosphere, wavelengths_nm):
    return build_optics(atmosphere, wavelengths_nm)


def transmittance(atmosphere, wavelengths_nm, altitude_m, dirs, *, distance_m=None,
                  steps=DEFAULT_TRANSMITTANCE_STEPS):
    """Transmittance of rays from the observer, in [0, 1].

    Without ``distance_m``: to the end of the atmosphere, shape (N, W); rays that hit the
    ground get 0 (they never reach space), rays that miss the atmosphere 1.
    With ``distance_m`` (M,) ascending: T over [0, d] for each distance, shape (N, M, W),
    non-increasing in d by construction (columns accumulate over consecutive intervals).
    """
    optics = _optics(atmosphere, wavelengths_nm)
    directions = check_directions(dirs, "dirs")
    r0 = optics.planet_radius_m + check_altitude(altitude_m)
    mu = directions[:, 2]
    hits_ground = mu < geometry.horizon_mu(r0, optics.planet_radius_m)
    t_start, t_end = geometry.ray_segment_in_atmosphere(r0, mu, hits_ground, optics.planet_radius_m,
                                                        optics.top_radius_m)
    if distance_m is None:
        columns = optical_depth.column_densities(optics, r0, mu, t_start, t_end, steps)
        result = np.exp(-optical_depth.optical_depth(optics, columns))
        reached_ground = single_scattering.ground_reached(r0, mu, hits_ground, optics.planet_radius_m,
                                                          optics.top_radius_m)
        result[reached_ground] = 0.0
        return result
    distances = np.atleast_1d(np.asarray(distance_m, dtype=np.float64))
    if np.any(distances < 0) or np.any(np.diff(distances) < 0) or not np.all(np.isfinite(distances)):
        raise ValueError("distance_m must be finite, >= 0 and ascending")
    total = np.zeros((directions.shape[0], optics.species_count))
    out = np.empty((directions.shape[0], distances.size, optics.wavelengths_nm.size))
    previous = np.zeros(directions.shape[0])
    for m, distance in enumerate(distances):
        low = np.clip(previous, t_start, t_end)
        high = np.clip(np.full_like(previous, distance), t_start, t_end)
        total = total + optical_depth.column_densities(optics, r0, mu, low, high, steps)
        out[:, m, :] = np.exp(-optical_depth.optical_depth(optics, total))
        previous = np.full_like(previous, distance)
    return out


def spectral_radiance(atmosphere, wavelengths_nm, view_dirs, sun_dir, altitude_m=0.0, *,
                      view_steps=single_scattering.DEFAULT_VIEW_STEPS, sun_transmittance="lut",
                      lut_size=optical_depth.DEFAULT_LUT_SIZE,
                      lut_steps=optical_depth.DEFAULT_LUT_STEPS, sun_steps=64,
                      backend="auto", include_ground=True):
    """Single-scattered sky radiance (N, W) in W·m⁻²·sr⁻¹·nm⁻¹ for unit view directions.

    Frame +Z up at the observer (``altitude_m`` above the ground).  The sun disc itself is
    not included (see kernels.sky.bake).  ``sun_transmittance="direct"`` integrates the
    sun's optical depth at every sample with ``sun_steps`` (slow, the converged reference);
    "lut" uses the column LUT.  Rays below the horizon include the ground's Lambertian
    reflection of the sun unless ``include_ground`` is False.
    """
    optics = _optics(atmosphere, wavelengths_nm)
    directions = check_directions(view_dirs)
    sun = geometry.check_unit_vector(sun_dir, "sun_dir")
    r0 = optics.planet_radius_m + check_altitude(altitude_m)
    steps = int(view_steps)
    if steps < 1:
        raise ValueError(f"view_steps must be >= 1, got {view_steps}")
    mu = directions[:, 2]
    hits_ground = mu < geometry.horizon_mu(r0, optics.planet_radius_m)
    cos_gamma = np.clip(directions @ sun, -1.0, 1.0)[:, None]
    if sun_transmittance not in ("lut", "direct"):
        raise ValueError(f"sun_transmittance must be 'lut' or 'direct', got '{sun_transmittance}'")
    module = native.sky_module(backend) if sun_transmittance == "lut" else None
    lut = (optical_depth.column_lut(optics, lut_size, lut_steps, backend)
           if sun_transmittance == "lut" else None)
    if module is not None:
        parts = native.inscatter(module, optics, lut, r0, mu, hits_ground, cos_gamma, sun[2], steps)
    else:
        parts = single_scattering.inscatter_numpy(optics, lut, r0, mu, hits_ground, cos_gamma, sun[2],
                                                  steps, sun_steps)
    parts = parts[:, 0]  # (N, S+1, W)
    radiance = np.zeros((directions.shape[0], optics.wavelengths_nm.size))
    for s, phase in enumerate(optics.phases):
        radiance += phase(cos_gamma[:, 0])[:, None] * parts[:, s, :]
    if include_ground:
        radiance += parts[:, -1, :]
    return radiance
