"""Single scattering along view rays: the NumPy reference of the sky's hot loop.

Radiance scattered once toward the observer along a view ray (Nishita et al. 1993, eq. 3;
Bruneton 2017 functions.glsl ComputeSingleScatteringIntegrand):

    L(λ) = Σₛ Pₛ(cos γ) ∫ T_view(0→t) · βₛ(λ) ρₛ(h(t)) · E_sun(λ) · T_sun(t) dt
           + [ray hits the ground] T_view(0→t_g) · (albedo/π) · E_sun · T_sun(t_g) · max(μ_s, 0)

with γ the angle between the view ray and the sun, T_sun = 0 where the ray to the sun hits
the planet (the Earth's shadow).  The ground term is the Lambertian reflection of the
direct sun only (no sky light on the ground: single scattering).

Because every phase function is wavelength-independent and γ is constant along the ray,
the kernel returns the integral per scattering species *without* its phase,
I[v, a, s, λ], plus the ground term as a last "species"; the caller multiplies by Pₛ(cos γ).
That keeps the 2D sky table smooth (the sharp aerosol forward peak is applied exactly per
pixel).

Quadrature: the ray [t₀, t₁] is cut into ``steps`` segments at t = t₀ + L·(i/steps)²
(observer inside the atmosphere: dense near the observer, where the density and
transmittance are highest) or uniformly (observer above the top).  Each segment uses the
density at its midpoint and is integrated exactly for a homogeneous segment
("energy-conserving" integration, Hillaire 2015, "Physically based and unified volumetric
rendering", eq. 5–6): ∫₀^Δt e^{−σₜ t} dt = (1 − e^{−σₜ Δt})/σₜ.  So radiance stays bounded by
the incident light even at 1000× densities, where a plain Riemann sum would overshoot.

Views are given by μ = cos(view zenith), a ground-hit flag (so the rays exactly at the
horizon can be assigned to the sky or ground side of the discontinuity), and for each
view ray a set of cos γ values (one per relative azimuth).  The local sun cosine at a
point t along the ray is μ_s(t) = (r₀ μ_s0 + t cos γ)/r(t).
"""
import numpy as np

from . import geometry
from .optical_depth import column_densities

DEFAULT_VIEW_STEPS = 32


def view_samples(t_start, t_end, steps, observer_inside):
    """Segment edges (steps+1, V) and midpoints (steps, V) along each ray (metres)."""
    edges_u = np.arange(steps + 1) / steps
    mid_u = (np.arange(steps) + 0.5) / steps
    length = t_end - t_start
    if observer_inside:
        edges = t_start + length * edges_u[:, None] ** 2
        mids = t_start + length * mid_u[:, None] ** 2
    else:
        edges = t_start + length * edges_u[:, None]
        mids = t_start + length * mid_u[:, None]
    return edges, mids


def sun_columns(optics, lut, radius_m, mu_sun, sun_steps):
    """Columns to the sun (..., K) and the shadow mask; by LUT or direct integration."""
    if lut is not None:
        return lut.lookup(radius_m, mu_sun)
    shadow = mu_sun < geometry.horizon_mu(radius_m, optics.planet_radius_m)
    t_end = geometry.distance_to_sphere_far(radius_m, mu_sun, optics.top_radius_m)
    return column_densities(optics, radius_m, mu_sun, 0.0, t_end, sun_steps), shadow


def inscatter_numpy(optics, lut, observer_radius_m, view_mu, hits_ground, cos_gamma, sun_mu,
                    steps=DEFAULT_VIEW_STEPS, sun_steps=64):
    """Per-species phase-free in-scattered radiance (V, A, S+1, W), W·m⁻²·sr⁻¹·nm⁻¹ × sr.

    ``lut``: a ColumnLUT for the sun's columns, or None to integrate them directly with
    ``sun_steps`` (the converged reference).  The last "species" is the ground term,
    already complete (no phase to apply).
    """
    r0 = float(observer_radius_m)
    planet, top = optics.planet_radius_m, optics.top_radius_m
    view_mu = np.asarray(view_mu, dtype=np.float64)
    hits_ground = np.asarray(hits_ground, dtype=bool)
    cos_gamma = np.asarray(cos_gamma, dtype=np.float64)
    views, azimuths = cos_gamma.shape
    wavelengths = optics.wavelengths_nm.size
    scatterers = optics.scattering_species.size
    out = np.zeros((views, azimuths, scatterers + 1, wavelengths))
    t_start, t_end = geometry.ray_segment_in_atmosphere(r0, view_mu, hits_ground, planet, top)
    edges, mids = view_samples(t_start, t_end, int(steps), r0 <= top)
    extinction = optics.extinction_per_m
    sun = optics.solar_irradiance_w_m2_nm
    transmittance_before = np.ones((views, wavelengths))
    for i in range(int(steps)):
        dt = edges[i + 1] - edges[i]
        if not np.any(dt > 0):
            continue
        t = mids[i]
        r = np.sqrt(np.maximum(r0 * r0 + 2.0 * r0 * view_mu * t + t * t, planet * planet))
        rho = optics.densities(r - planet)                      # (K, V)
        sigma_t = rho.T @ extinction                            # (V, W)
        tau = sigma_t * dt[:, None]
        # (1 − e^{−σΔt})/σ, → Δt as σ → 0 (Hillaire 2015 eq. 5–6).
        safe = np.where(sigma_t > 0, sigma_t, 1.0)
        segment = np.where(sigma_t > 0, -np.expm1(-tau) / safe, dt[:, None])
        weight = transmittance_before * segment * sun           # (V, W)
        mu_sun = np.clip((r0 * sun_mu + t[:, None] * cos_gamma) / r[:, None], -1.0, 1.0)
        columns, shadow = sun_columns(optics, lut, np.broadcast_to(r[:, None], mu_sun.shape),
                                      mu_sun, sun_steps)
        sun_transmittance = np.exp(-(columns @ extinction))     # (V, A, W)
        sun_transmittance[shadow] = 0.0
        lit = weight[:, None, :] * sun_transmittance
        for s, k in enumerate(optics.scattering_species):
            scattering = rho[k][:, None] * optics.scattering_per_m[s][None, :]  # (V, W)
            out[:, :, s, :] += lit * scattering[:, None, :]
        transmittance_before = transmittance_before * np.exp(-tau)
    if optics.ground_albedo > 0 and np.any(hits_ground):
        mu_ground = np.clip((r0 * sun_mu + t_end[:, None] * cos_gamma) / planet, -1.0, 1.0)
        columns, shadow = sun_columns(optics, lut, np.full(mu_ground.shape, planet), mu_ground, sun_steps)
        sun_transmittance = np.exp(-(columns @ extinction))
        sun_transmittance[shadow] = 0.0
        irradiance = sun * sun_transmittance * np.maximum(mu_ground, 0.0)[..., None]
        reached = ground_reached(r0, view_mu, hits_ground, planet, top)
        term = (optics.ground_albedo / np.pi) * transmittance_before[:, None, :] * irradiance
        out[:, :, scatterers, :] = np.where(reached[:, None, None], term, 0.0)
    return out


def ground_reached(observer_radius_m, view_mu, hits_ground, planet_radius_m, top_radius_m):
    """Which ground-hitting rays actually reach the ground (from space: those that enter)."""
    if observer_radius_m <= top_radius_m:
        return np.asarray(hits_ground, dtype=bool)
    discriminant = observer_radius_m ** 2 * (np.asarray(view_mu) ** 2 - 1.0) + planet_radius_m ** 2
    return np.asarray(hits_ground, dtype=bool) & (discriminant >= 0) & (np.asarray(view_mu) < 0)
