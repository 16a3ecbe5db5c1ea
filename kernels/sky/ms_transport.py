"""Transport along rays for the multiple-scattering tables: the NumPy reference of sky_ms.c.

One march serves every use: the orders of the accurate tables, the final gather of the
view rays, and the LUT of the fast method.  A ray starts at radius r with direction
cosine μ; for each of its (μ_s, φ) "combos" (the sun's cosine at the ray's origin and the
azimuth of the ray from the sun's vertical plane) it returns

    L = ∫ T(0→t) J(x(t), ω) dt + [ray reaches the ground] T(0→t_g) · G(μ_s at the ground)

(W·m⁻²·sr⁻¹·nm⁻¹), the radiance transfer equation without the direct sun (Chandrasekhar
1960 §11; Bruneton & Neyret 2008 eq. 1–5).  The source J is one of (``Source.kind``):

* ``sun``: the first scattering of sunlight, Σ_s β_s ρ_s P_s(ν) E_sun T_sun (zero in the
  Earth's shadow), and the ground G = (α/π) E_sun T_sun max(μ_s, 0) (Nishita et al. 1993
  eq. 3; Bruneton 2017 ComputeSingleScatteringIntegrand);
* ``table``: Σ_s β_s ρ_s(h) C_s(r, μ_s, θ, φ) with C_s looked up in the accurate tables
  (:mod:`kernels.sky.ms_grid`), and G = (α/π) E(μ_s) from a ground-irradiance table
  (Bruneton 2017 ComputeMultipleScatteringIntegrand / ComputeIndirectIrradiance);
* ``psi``: Σ_s β_s ρ_s Ψ_ms(h, μ_s), Hillaire 2020 eq. 11 (isotropic multiple
  scattering), ground as for ``table``;
* ``unit``: Σ_s β_s ρ_s (a unit isotropic radiance field, Hillaire 2020 eq. 8's L_f), no
  ground.

Quadrature: the ray inside the atmosphere is split at its periapsis t_p = −rμ; each
monotone piece gets ``steps`` segments crowded toward its low end (descending piece
t = t_p − ℓ(1 − u)², ascending t = t_p + ℓu², u uniform), where the density is highest.
Each segment uses the density at its midpoint and is integrated exactly for a
homogeneous segment, ∫₀^Δt e^{−σt} dt = (1 − e^{−σΔt})/σ (Hillaire 2015 eq. 5–6), with the
transmittance accumulated segment by segment (Beer–Lambert).
"""
import dataclasses

import numpy as np

from . import geometry, ms_grid


@dataclasses.dataclass
class Source:
    """What is scattered along the rays (see the module docstring); arrays in SI units."""

    kind: str                                  # "sun", "table", "psi", "unit"
    ground_albedo: np.ndarray = None           # (W,)
    lut: object = None                         # ColumnLUT (sun)
    phases: tuple = ()                         # per scattering species (sun)
    tables: np.ndarray = None                  # (S, n_r, n_θ, n_φ, n_s, W) normalised (table)
    table_log_scale: np.ndarray = None         # (n_r, n_s) log of their scale (ms_accurate.scale_of)
    grid: object = None                        # ms_grid.Grid (table)
    psi: np.ndarray = None                     # (n_h, n_μs, W) (psi)
    ground_nodes_rad: np.ndarray = None        # (n_g,) increasing sun zenith at the ground of the ground table
    ground_irradiance: np.ndarray = None       # (n_g, W) W·m⁻²·nm⁻¹ (table, psi), > 0
    tables_finite: bool = False                # ``tables`` already checked finite (and read-only): the C path
                                               # skips its own check (sky_ms.c)


def ground_albedo_spectrum(optics):
    """The ground's Lambertian albedo at the optics' wavelengths (W,), dimensionless."""
    albedo = getattr(optics, "ground_albedo_spectrum", None)
    if albedo is None:
        albedo = np.full(optics.wavelengths_nm.size, float(optics.ground_albedo))
    return np.asarray(albedo, dtype=np.float64)


def piece_samples(t_start, t_end, periapsis, steps):
    """Segment edges (2·steps + 1,) and midpoints (2·steps,) of one ray, both pieces."""
    u_edges = np.arange(steps + 1) / steps
    u_mid = (np.arange(steps) + 0.5) / steps
    split = np.clip(periapsis, t_start, t_end)
    down, up = split - t_start, t_end - split
    edges = np.concatenate([split - down * (1.0 - u_edges) ** 2, (split + up * u_edges ** 2)[1:]])
    mids = np.concatenate([split - down * (1.0 - u_mid) ** 2, split + up * u_mid ** 2])
    return edges, mids


def psi_lookup(psi, thickness_m, altitude_m, mu_s):
    """Bilinear Ψ_ms (…, W) on uniform altitude × uniform μ_s ∈ [−1, 1] nodes (Hillaire 2020 §5.2)."""
    n_h, n_mu = psi.shape[:2]
    ih, wh = ms_grid._locate_uniform(np.asarray(altitude_m) / thickness_m, n_h)
    im, wm = ms_grid._locate_uniform(0.5 * (np.asarray(mu_s) + 1.0), n_mu)
    wh, wm = wh[..., None], wm[..., None]
    return ((1 - wh) * ((1 - wm) * psi[ih, im] + wm * psi[ih, im + 1])
            + wh * ((1 - wm) * psi[ih + 1, im] + wm * psi[ih + 1, im + 1]))


def ground_log(irradiance):
    """log E floored at 1e-300: the ground table is interpolated in log (it falls by orders of
    magnitude into the Earth's shadow, as the scattering tables do, ms_accurate.scale_of)."""
    return np.log(np.maximum(irradiance, 1e-300))


def ground_lookup(source, mu_s):
    """G = (α/π)·E(μ_s) (…, W), log-linear in the sun zenith at the ground, ends clamped."""
    i0, w = ms_grid._locate_nodes(np.arccos(np.clip(mu_s, -1.0, 1.0)), source.ground_nodes_rad)
    w = w[..., None]
    table = ground_log(source.ground_irradiance)
    return (source.ground_albedo / np.pi) * np.exp((1.0 - w) * table[i0] + w * table[i0 + 1])


def _source_at(optics, source, r, mu, mu_s, nu, rho, phase_values):
    """J (rays, S, F, W) at the sample points; ``rho`` (K, rays), r/mu (rays,), mu_s/nu (rays, S, F)."""
    betas = optics.scattering_per_m                                   # (s, W)
    species = optics.scattering_species
    if source.kind == "unit":
        return (rho[species].T @ betas)[:, None, None, :]
    if source.kind == "sun":
        columns, shadow = source.lut.lookup(np.broadcast_to(r[:, None, None], mu_s.shape), mu_s)
        sun_t = np.exp(-(columns @ optics.extinction_per_m)) * optics.solar_irradiance_w_m2_nm
        sun_t[shadow] = 0.0
        total = 0.0
        for s, k in enumerate(species):
            total = total + (rho[k][:, None, None] * phase_values[s])[..., None] * betas[s]
        return total * sun_t
    altitude = r - optics.planet_radius_m
    if source.kind == "psi":
        psi = psi_lookup(source.psi, optics.top_radius_m - optics.planet_radius_m,
                         np.broadcast_to(altitude[:, None, None], mu_s.shape), mu_s)
        return (rho[species].T @ betas)[:, None, None, :] * psi
    cos_phi = ms_grid.cos_azimuth(mu[:, None, None], mu_s, nu)
    located = ms_grid.locate(source.grid, np.broadcast_to(r[:, None, None], mu_s.shape),
                             np.broadcast_to(mu[:, None, None], mu_s.shape), mu_s, cos_phi)
    total = 0.0
    for s, k in enumerate(species):
        total = total + (rho[k][:, None, None, None] * betas[s]) * ms_grid.interpolate(source.tables[s], located)
    return total * ms_grid.interpolate_scale(source.table_log_scale, located)[..., None]


def transport_numpy(optics, ray_r, ray_mu, ray_hits_ground, combo_mu_s, combo_cos_phi, source, steps):
    """Radiance (rays, S, F, W) of rays (r, μ, ground flag) for sun cosines μ_s (rays, S) × cos φ (rays, F).

    ``combo_mu_s`` and ``combo_cos_phi`` give each ray its own sun cosines and azimuths
    (1-D arrays are shared by all rays).
    """
    ray_r = np.asarray(ray_r, dtype=np.float64)
    ray_mu = np.asarray(ray_mu, dtype=np.float64)
    hits = np.asarray(ray_hits_ground, dtype=bool)
    mu_s0 = np.broadcast_to(np.asarray(combo_mu_s, dtype=np.float64), (ray_r.size, np.shape(combo_mu_s)[-1]))
    cos_phi0 = np.broadcast_to(np.asarray(combo_cos_phi, dtype=np.float64), (ray_r.size, np.shape(combo_cos_phi)[-1]))
    planet, top = optics.planet_radius_m, optics.top_radius_m
    rays, wavelengths = ray_r.size, optics.wavelengths_nm.size
    sin_mu = np.sqrt(np.maximum(0.0, 1.0 - ray_mu ** 2))
    sin_s = np.sqrt(np.maximum(0.0, 1.0 - mu_s0 ** 2))
    nu = np.clip(ray_mu[:, None, None] * mu_s0[:, :, None]
                 + sin_mu[:, None, None] * sin_s[:, :, None] * cos_phi0[:, None, :], -1.0, 1.0)
    phase_values = [phase(nu) for phase in source.phases] if source.kind == "sun" else None
    t_start = np.empty(rays)
    t_end = np.empty(rays)
    for n in range(rays):
        a, b = geometry.ray_segment_in_atmosphere(ray_r[n], ray_mu[n], hits[n], planet, top)
        t_start[n], t_end[n] = float(a), float(b)
    samples = [piece_samples(t_start[n], t_end[n], -ray_r[n] * ray_mu[n], int(steps)) for n in range(rays)]
    edges = np.stack([e for e, _ in samples])                          # (rays, 2 steps + 1)
    mids = np.stack([m for _, m in samples])                           # (rays, 2 steps)
    out = np.zeros((rays, mu_s0.shape[1], cos_phi0.shape[1], wavelengths))
    transmittance = np.ones((rays, wavelengths))
    r0 = ray_r[:, None, None]
    for i in range(mids.shape[1]):
        dt = edges[:, i + 1] - edges[:, i]
        if not np.any(dt > 0):
            continue
        t = mids[:, i]
        r = np.sqrt(np.maximum(ray_r ** 2 + 2.0 * ray_r * ray_mu * t + t * t, planet * planet))
        rho = optics.densities(r - planet)                             # (K, rays)
        sigma_t = rho.T @ optics.extinction_per_m                      # (rays, W)
        tau = sigma_t * dt[:, None]
        safe = np.where(sigma_t > 0, sigma_t, 1.0)
        segment = np.where(sigma_t > 0, -np.expm1(-tau) / safe, dt[:, None])
        weight = np.where((dt > 0)[:, None], transmittance * segment, 0.0)
        mu = np.clip((ray_r * ray_mu + t) / r, -1.0, 1.0)
        mu_s = np.clip((r0 * mu_s0[:, :, None] + t[:, None, None] * nu) / r[:, None, None], -1.0, 1.0)
        source_values = _source_at(optics, source, r, mu, mu_s, nu, rho, phase_values)
        out += weight[:, None, None, :] * source_values
        transmittance = transmittance * np.exp(-tau)
    if source.kind != "unit":
        reached = _reaches_ground(ray_r, ray_mu, hits, planet, top)
        if np.any(reached):
            mu_g = np.clip((r0 * mu_s0[:, :, None] + t_end[:, None, None] * nu) / planet, -1.0, 1.0)
            if source.kind == "sun":
                columns, shadow = source.lut.lookup(np.full(mu_g.shape, planet), mu_g)
                sun_t = np.exp(-(columns @ optics.extinction_per_m)) * optics.solar_irradiance_w_m2_nm
                sun_t[shadow] = 0.0
                ground = (source.ground_albedo / np.pi) * sun_t * np.maximum(mu_g, 0.0)[..., None]
            else:
                ground = ground_lookup(source, mu_g)
            out += np.where(reached[:, None, None, None], transmittance[:, None, None, :] * ground, 0.0)
    return out


def _reaches_ground(ray_r, ray_mu, hits, planet, top):
    """Ground-hitting rays that reach it (from above the top: only those that enter)."""
    discriminant = ray_r ** 2 * (ray_mu ** 2 - 1.0) + planet ** 2
    return hits & ((ray_r <= top) | ((discriminant >= 0) & (ray_mu < 0)))
