"""Independent spectral Monte Carlo solver of the spherical-shell sky, for tests and benches only.

It shares nothing with the kernels' quadratures: it reads only the model (densities,
coefficients, phase functions, solar spectrum, albedo, radii) and solves the radiative
transfer equation by backward path tracing (Kajiya 1986; Pharr, Jakob & Humphreys,
"Physically Based Rendering", 4th ed., ch. 14):

* free paths by delta (Woodcock) tracking (Woodcock et al. 1965; PBRT 4 §14.2.2) with a
  majorant per path segment: σ̄(λ) = Σ_k σ_t,k(λ)·max_{h ≥ h_min} ρ_k(h), h_min the lowest
  altitude of the segment (a suffix maximum of each density profile sampled every 10 m,
  raised by 2 %), so the majorant is valid for any profile and tight for rays high up;
* next-event estimation of the sun at every vertex, its transmittance by ratio tracking
  (Novák, Selle & Jarosz 2014, eq. 6), unbiased, 0 where the sun ray hits the planet;
* at a collision the path weight is multiplied by the single-scattering albedo σ_s/σ_t,
  the scattering species is chosen in proportion to β_s ρ_s and the new direction is
  drawn from its phase function (inverse CDF tabulated on 20 001 angles); at the
  Lambertian ground the weight is multiplied by the albedo and the direction drawn
  cosine-weighted; Russian roulette below weight 0.05 (unbiased).

Every path adds its next-event contributions to the order (number of interactions so
far, the ground counting as one) they belong to, so the result holds the radiance by
scattering order too.  The noise estimate is the standard error of the mean over the
independent paths.  The sun disc itself is never counted (as in the kernels' sky).
"""
import dataclasses

import numpy as np

from kernels.sky.optics import build_optics

PHASE_TABLE_SIZE = 20001
ROULETTE_WEIGHT = 0.05
MAJORANT_SAFETY = 1.02
DENSITY_TABLE_STEP_M = 10.0


@dataclasses.dataclass
class Result:
    radiance: np.ndarray          # (N, W) mean, W·m⁻²·sr⁻¹·nm⁻¹
    standard_error: np.ndarray    # (N, W)
    by_order: np.ndarray          # (N, W, max_order) mean contribution of each order
    paths: int


class _Medium:
    def __init__(self, optics):
        self.optics = optics
        self.planet = optics.planet_radius_m
        self.top = optics.top_radius_m
        heights = np.arange(0.0, self.top - self.planet + DENSITY_TABLE_STEP_M, DENSITY_TABLE_STEP_M)
        rho = optics.densities(heights)                                     # (K, H)
        self.heights = heights
        self.suffix_max = np.maximum.accumulate(rho[:, ::-1], axis=1)[:, ::-1] * MAJORANT_SAFETY
        self.extinction = optics.extinction_per_m                            # (K, W)
        self.scattering = np.zeros_like(self.extinction)
        self.scattering[optics.scattering_species] = optics.scattering_per_m
        self.phase_cdfs = [_phase_inverse_cdf(p) for p in optics.phases]

    def majorant(self, h_min, lam):
        index = np.clip(np.floor(h_min / DENSITY_TABLE_STEP_M).astype(np.intp), 0, self.heights.size - 1)
        return np.einsum("kp,kp->p", self.suffix_max[:, index], self.extinction[:, lam])

    def coefficients(self, position, lam):
        """(σ_t (P,), per-species scattering (S, P)) at positions (P, 3)."""
        h = np.maximum(np.linalg.norm(position, axis=1) - self.planet, 0.0)
        rho = self.optics.densities(h)                                       # (K, P)
        sigma_t = np.einsum("kp,kp->p", rho, self.extinction[:, lam])
        species = self.optics.scattering_species
        scattering = rho[species] * self.scattering[species][:, lam]
        return sigma_t, scattering


def _phase_inverse_cdf(phase):
    gamma = np.linspace(0.0, np.pi, PHASE_TABLE_SIZE)
    pdf = phase(np.cos(gamma)) * 2.0 * np.pi * np.sin(gamma)
    cdf = np.concatenate([[0.0], np.cumsum(0.5 * (pdf[1:] + pdf[:-1]) * np.diff(gamma))])
    return cdf / cdf[-1], gamma


def _segment(position, direction, planet, top):
    """(t_end, hits_ground, h_min) of rays from inside the shell."""
    b = np.einsum("pi,pi->p", position, direction)
    c = np.einsum("pi,pi->p", position, position)
    disc_ground = b * b - c + planet * planet
    t_ground = -b - np.sqrt(np.maximum(disc_ground, 0.0))
    # A ray from the ground itself gives t_ground = 0 up to rounding (±1e-9·R): still a hit.
    hits = (disc_ground > 0) & (t_ground >= -1e-9 * planet) & (b < 0)
    t_ground = np.maximum(t_ground, 0.0)
    t_top = -b + np.sqrt(np.maximum(b * b - c + top * top, 0.0))
    t_end = np.where(hits, t_ground, t_top)
    t_closest = np.clip(-b, 0.0, t_end)
    closest = np.sqrt(np.maximum(c + 2.0 * b * t_closest + t_closest ** 2, 0.0))
    return t_end, hits, np.maximum(closest - planet, 0.0)


def _orthonormal(n):
    helper = np.where(np.abs(n[:, 2:3]) < 0.9, np.array([[0.0, 0.0, 1.0]]), np.array([[1.0, 0.0, 0.0]]))
    u = np.cross(n, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return u, np.cross(n, u)


def _rotate(axis, cos_theta, phi):
    u, v = _orthonormal(axis)
    sin_theta = np.sqrt(np.maximum(0.0, 1.0 - cos_theta ** 2))
    d = (axis * cos_theta[:, None] + u * (sin_theta * np.cos(phi))[:, None] + v * (sin_theta * np.sin(phi))[:, None])
    return d / np.linalg.norm(d, axis=1, keepdims=True)


class Solver:
    def __init__(self, optics, sun_dir, rng):
        self.medium = _Medium(optics)
        self.sun = np.asarray(sun_dir, dtype=np.float64) / np.linalg.norm(sun_dir)
        self.rng = rng
        self.albedo = np.broadcast_to(np.asarray(getattr(optics, "ground_albedo_spectrum", None)
                                                 if getattr(optics, "ground_albedo_spectrum", None) is not None
                                                 else optics.ground_albedo, dtype=np.float64),
                                      optics.wavelengths_nm.shape)
        self.solar = optics.solar_irradiance_w_m2_nm

    def free_path(self, position, direction, lam, t_end, h_min):
        """Delta tracking: distance to the first real collision (inf where none before t_end)."""
        majorant = self.medium.majorant(h_min, lam)
        t = np.zeros(position.shape[0])
        result = np.full(position.shape[0], np.inf)
        active = np.flatnonzero(majorant > 0)
        while active.size:
            t[active] -= np.log1p(-self.rng.random(active.size)) / majorant[active]
            inside = t[active] < t_end[active]
            active = active[inside]
            if not active.size:
                break
            sigma_t, _ = self.medium.coefficients(position[active] + t[active, None] * direction[active], lam[active])
            real = self.rng.random(active.size) * majorant[active] < sigma_t
            result[active[real]] = t[active[real]]
            active = active[~real]
        return result

    def sun_transmittance(self, position, lam):
        """Ratio-tracking estimate of T to the sun (0 where the planet is in the way)."""
        direction = np.broadcast_to(self.sun, position.shape)
        t_end, hits, h_min = _segment(position, direction, self.medium.planet, self.medium.top)
        majorant = self.medium.majorant(h_min, lam)
        weight = np.where(hits, 0.0, 1.0)
        t = np.zeros(position.shape[0])
        active = np.flatnonzero(~hits & (majorant > 0))
        while active.size:
            t[active] -= np.log1p(-self.rng.random(active.size)) / majorant[active]
            active = active[t[active] < t_end[active]]
            if not active.size:
                break
            sigma_t, _ = self.medium.coefficients(position[active] + t[active, None] * self.sun, lam[active])
            weight[active] *= 1.0 - np.minimum(sigma_t / majorant[active], 1.0)
            active = active[weight[active] > 0]
        return weight

    def sample_phase(self, species, direction):
        cos_theta = np.empty(direction.shape[0])
        for s, (cdf, gamma) in enumerate(self.medium.phase_cdfs):
            chosen = species == s
            if np.any(chosen):
                cos_theta[chosen] = np.cos(np.interp(self.rng.random(int(chosen.sum())), cdf, gamma))
        return _rotate(direction, cos_theta, 2.0 * np.pi * self.rng.random(direction.shape[0]))

    def trace(self, position, direction, lam, max_order):
        """Contributions (P, max_order) of paths from ``position`` along ``direction``."""
        count = position.shape[0]
        tally = np.zeros((count, max_order))
        weight = np.ones(count)
        index = np.arange(count)
        planet = self.medium.planet
        for order in range(max_order):
            if not index.size:
                break
            pos, dirs, lams = position[index], direction[index], lam[index]
            t_end, hits, h_min = _segment(pos, dirs, planet, self.medium.top)
            t = self.free_path(pos, dirs, lams, t_end, h_min)
            collided = np.isfinite(t)
            grounded = ~collided & hits
            alive = collided | grounded
            t = np.where(collided, t, t_end)
            new_pos = pos + t[:, None] * dirs
            normal = new_pos / np.linalg.norm(new_pos, axis=1, keepdims=True)
            new_dirs = dirs.copy()
            w = weight[index]
            if np.any(collided):
                c = np.flatnonzero(collided)
                sigma_t, scattering = self.medium.coefficients(new_pos[c], lams[c])
                cos_sun = dirs[c] @ self.sun
                phase = sum(scattering[s] * p(cos_sun) for s, p in enumerate(self.medium.optics.phases)) \
                    if scattering.shape[0] else np.zeros(c.size)
                sun_t = self.sun_transmittance(new_pos[c], lams[c])
                tally[index[c], order] += w[c] * phase / sigma_t * self.solar[lams[c]] * sun_t
                total_s = scattering.sum(axis=0)
                w[c] *= total_s / sigma_t
                if scattering.shape[0]:
                    cumulative = np.cumsum(scattering, axis=0) / np.maximum(total_s, 1e-300)
                    species = (self.rng.random(c.size)[None, :] > cumulative).sum(axis=0)
                    species = np.minimum(species, scattering.shape[0] - 1)
                    new_dirs[c] = self.sample_phase(species, dirs[c])
            if np.any(grounded):
                g = np.flatnonzero(grounded)
                mu_s = normal[g] @ self.sun
                albedo = self.albedo[lams[g]]
                new_pos[g] = normal[g] * (planet + 1e-3)
                sun_t = np.where(mu_s > 0, self.sun_transmittance(new_pos[g], lams[g]), 0.0)
                tally[index[g], order] += w[g] * albedo / np.pi * self.solar[lams[g]] * sun_t * np.maximum(mu_s, 0)
                w[g] *= albedo
                cos_theta = np.sqrt(self.rng.random(g.size))
                new_dirs[g] = _rotate(normal[g], cos_theta, 2.0 * np.pi * self.rng.random(g.size))
            small = alive & (w < ROULETTE_WEIGHT)
            survive = self.rng.random(index.size)
            keep = ~small | (survive < w / ROULETTE_WEIGHT)
            w = np.where(small & keep, ROULETTE_WEIGHT, w)
            alive &= keep & (w > 0)
            weight[index] = w
            position[index], direction[index] = new_pos, new_dirs
            index = index[alive]
        return tally


def radiance(atmosphere, wavelengths_nm, view_dirs, sun_dir, altitude_m=0.0, *, paths=2000, seed=0,
             max_order=40, optics=None):
    """Monte Carlo sky radiance (:class:`Result`) at view directions (+Z up at the observer).

    ``paths`` per direction and wavelength; ``optics`` overrides the atmosphere's (e.g. a
    spectral ground albedo).  Orders beyond ``max_order`` are dropped (their weight is
    below the noise for any Earth-like atmosphere at the default 40).
    """
    optics = build_optics(atmosphere, wavelengths_nm) if optics is None else optics
    views = np.atleast_2d(np.asarray(view_dirs, dtype=np.float64))
    views = views / np.linalg.norm(views, axis=1, keepdims=True)
    n_dirs, n_wl = views.shape[0], optics.wavelengths_nm.size
    rng = np.random.default_rng(seed)
    solver = Solver(optics, sun_dir, rng)
    observer = np.array([0.0, 0.0, optics.planet_radius_m + float(altitude_m)])
    dir_index, lam_index, _ = np.meshgrid(np.arange(n_dirs), np.arange(n_wl), np.arange(paths), indexing="ij")
    dir_index, lam_index = dir_index.ravel(), lam_index.ravel()
    position = np.broadcast_to(observer, (dir_index.size, 3)).copy()
    direction = views[dir_index].copy()
    tally = solver.trace(position, direction, lam_index, max_order)
    per_path = tally.sum(axis=1).reshape(n_dirs, n_wl, paths)
    mean = per_path.mean(axis=2)
    error = per_path.std(axis=2, ddof=1) / np.sqrt(paths)
    return Result(mean, error, tally.reshape(n_dirs, n_wl, paths, max_order).mean(axis=2), paths)


def radiance_in_batches(atmosphere, wavelengths_nm, view_dirs, sun_dir, altitude_m=0.0, *, batch, max_paths,
                        target_noise=0.0, seed=0, **options):
    """:func:`radiance` in independent batches of ``batch`` paths (seeds ``seed``·100000 + b), so that
    memory stays that of one batch: the mean of the batches' means, σ = √(Σ σ_b²)/B (the standard
    error of a mean of B independent means).  Batches are added until the median relative σ/L of
    all directions and wavelengths is at most ``target_noise`` (0: run all of them) or the next
    batch would pass ``max_paths``; ``Result.paths`` is the number used."""
    means, errors, orders = [], [], []
    while True:
        result = radiance(atmosphere, wavelengths_nm, view_dirs, sun_dir, altitude_m, paths=batch,
                          seed=seed * 100000 + len(means), **options)
        means.append(result.radiance)
        errors.append(result.standard_error)
        orders.append(result.by_order)
        mean = np.mean(means, axis=0)
        error = np.sqrt(np.sum(np.square(errors), axis=0)) / len(means)
        paths = batch * len(means)
        if np.median(error / np.maximum(mean, 1e-300)) <= target_noise or paths + batch > max_paths:
            return Result(mean, error, np.mean(orders, axis=0), paths)
