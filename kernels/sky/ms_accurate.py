"""Accurate multiple scattering: scattering orders on our own 4D grid (Bruneton & Neyret 2008).

Order by order (Bruneton & Neyret 2008 §4, "Precomputations", eq. 7–9; Bruneton 2017
functions.glsl ComputeScatteringDensity, ComputeIndirectIrradiance,
ComputeMultipleScattering), with L⁽ⁿ⁾ the radiance of light that interacted n times
(scattering or ground reflection):

1. L⁽¹⁾ at every grid point and incident direction: the single scattering of sunlight
   plus the ground's Lambertian reflection of the direct sun (transport source "sun");
2. E⁽ⁿ⁾(μ_s) = ∫_{2π⁺} L⁽ⁿ⁾(R, μ_s, ω) μ dω, the ground irradiance by the order-n sky;
3. C_s⁽ⁿ⁺¹⁾(r, μ_s, θ, φ) = ∫_{4π} P_s(ω·ω′) L⁽ⁿ⁾(r, μ_s, ω′) dω′ per scattering species s
   (the scattering density is J⁽ⁿ⁺¹⁾ = Σ_s β_s ρ_s C_s⁽ⁿ⁺¹⁾);
4. L⁽ⁿ⁺¹⁾ = transport of J⁽ⁿ⁺¹⁾ plus the ground G⁽ⁿ⁺¹⁾ = (α/π) E⁽ⁿ⁾ seen through the
   transmittance (source "table");

until the order ``max_order`` or until the newest C adds less than ``tolerance`` of the
sum so far (L1 norm over the table, the worst wavelength).  The result keeps
C_ms = Σ_{n≥2} C⁽ⁿ⁾ and the sky's ground irradiance E_sky = Σ_{n≥1} E⁽ⁿ⁾; a view ray then
gets its multiple scattering by one more transport of (C_ms, E_sky) (the final gather).

The angular integral of step 3 is a matrix product: the incident directions are the
per-radius Gauss × azimuth quadrature of :mod:`kernels.sky.ms_grid`, and each matrix entry
is the phase function averaged over the incident direction's quadrature cell (its μ cell
bounded by the cumulative Gauss weights, its φ cell by the azimuth midpoints, both ±φ
halves), from a sub-grid of ``PHASE_SUBSAMPLES``² points, then each row scaled to sum to 1
so that scattering conserves energy exactly whatever the resolution (the renormalised
discrete-ordinates phase matrix, e.g. Wiscombe 1977 §2).  The cell average keeps the
energy of a forward peak (aerosol g ≈ 0.8) that falls between nodes.  The matrices depend
only on the phases and the grid, not on wavelengths, and are cached.
"""
import collections
import dataclasses
import threading

import numpy as np

from . import ms_grid, ms_transport

PHASE_SUBSAMPLES = 3
DEFAULT_MAX_ORDER = 6    # + the geometric tail: within 0.04 % of 8 orders, 4 are 0.4–0.8 % off (docs/TRADEOFFS.md)
DEFAULT_TOLERANCE = 1e-3
MAX_TAIL_RATIO = 0.9

_PHASE_CACHE = collections.OrderedDict()
_PHASE_LOCK = threading.Lock()


@dataclasses.dataclass
class AccurateTables:
    """The accurate multiple-scattering tables of one atmosphere and wavelength set."""

    grid: ms_grid.Grid
    wavelengths_nm: np.ndarray
    scattering_ms: np.ndarray      # C_ms/g (S, n_r, n_θ, n_φ, n_s, W), normalised (ms_grid.normalise)
    log_scale: np.ndarray          # log g (n_r, n_s), g in W·m⁻²·sr⁻¹·nm⁻¹
    ground_irradiance: np.ndarray  # E_sky (n_s, W), W·m⁻²·nm⁻¹, at the ground's sun zenith nodes (grid.sun_zenith_rad[0])
    order_norms: np.ndarray        # (orders, W): L1 norm of each order's C (orders 2, 3, ...)
    ground_norms: np.ndarray       # (orders, W): L1 norm of E⁽ⁿ⁾ (orders 1, 2, ...)
    orders: int                    # highest scattering order included

    def __post_init__(self):
        # Checked once here, kept read-only: the gathers' C transport then skips checking
        # these tens of MB on every call (kernels/_native/src/sky_ms.c, tables_finite).
        for name in ("scattering_ms", "log_scale", "ground_irradiance"):
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if not np.all(np.isfinite(value)):
                raise ValueError(f"multiple_scattering.{name}: must be finite")
            value = value if value.flags.owndata or value.base is None else value.copy()
            value.flags.writeable = False
            setattr(self, name, value)

    def scattering(self):
        """C_ms (S, n_r, n_θ, n_φ, n_s, W) in W·m⁻²·sr⁻¹·nm⁻¹ at the nodes (the tables times their scale)."""
        return self.scattering_ms * np.exp(self.log_scale)[None, :, None, None, :, None]


def phase_matrices(grid, phases, subsamples=PHASE_SUBSAMPLES):
    """(S, n_r, n_θ·n_φ, n_q·n_φ) cell-averaged, row-normalised phase matrices (cached)."""
    key = (grid.planet_radius_m, grid.top_radius_m, grid.size, tuple(phases), int(subsamples))
    with _PHASE_LOCK:
        if key in _PHASE_CACHE:
            _PHASE_CACHE.move_to_end(key)
            return _PHASE_CACHE[key]
    n = int(subsamples)
    frac = (np.arange(n) + 0.5) / n
    mu_out = np.cos(grid.view_zenith_rad)[:, None]
    sin_out = np.sqrt(np.maximum(0.0, 1.0 - mu_out ** 2))
    phi_out = grid.azimuth_rad[None, :]
    half = 0.5 * np.pi / (grid.size.azimuth - 1)
    phi_lo = np.maximum(grid.azimuth_rad - half, 0.0)
    phi_hi = np.minimum(grid.azimuth_rad + half, np.pi)
    phi_sub = phi_lo[:, None] + (phi_hi - phi_lo)[:, None] * frac[None, :]          # (n_φ, n)
    phi_width = ((phi_hi - phi_lo) / n)[:, None]
    out = np.empty((len(phases), grid.size.altitudes, mu_out.size * phi_out.size,
                    grid.quad_mu.shape[1] * grid.size.azimuth))
    for i in range(grid.size.altitudes):
        edges = grid.quad_edges[i]
        mu_sub = edges[:-1, None] + np.diff(edges)[:, None] * frac[None, :]         # (n_q, n)
        mu_width = (np.diff(edges) / n)[:, None]
        sin_sub = np.sqrt(np.maximum(0.0, 1.0 - mu_sub ** 2))
        # cos Θ for out (θ, φ) × in (q, sub μ) × (l', sub φ) × (±φ)
        base = mu_out[:, :, None, None, None, None] * mu_sub[None, None, :, :, None, None]
        cross = sin_out[:, :, None, None, None, None] * sin_sub[None, None, :, :, None, None]
        for s, phase in enumerate(phases):
            total = 0.0
            for sign in (1.0, -1.0):
                delta = phi_out[:, :, None, None, None, None] - sign * phi_sub[None, None, None, None, :, :]
                cos_theta = np.clip(base + cross * np.cos(delta), -1.0, 1.0)
                total = total + phase(cos_theta)
            weighted = total * mu_width[None, None, :, :, None, None] * phi_width[None, None, None, None, :, :]
            matrix = weighted.sum(axis=(3, 5)).reshape(mu_out.size * phi_out.size, -1)
            out[s, i] = matrix / matrix.sum(axis=1, keepdims=True)
    with _PHASE_LOCK:
        _PHASE_CACHE[key] = out
        while len(_PHASE_CACHE) > 4:
            _PHASE_CACHE.popitem(last=False)
    return out


def grid_rays(grid):
    """(r, μ, ground flag) of every grid ray (n_r·n_q,), their sun cosines (n_r·n_q, n_s) and
    the shared cos φ (n_φ,)."""
    ray_r = np.repeat(grid.radii_m, grid.quad_mu.shape[1])
    ray_mu = grid.quad_mu.ravel()
    horizon = -np.sqrt(np.maximum(0.0, 1.0 - (grid.planet_radius_m / ray_r) ** 2))
    ray_mu_s = np.repeat(grid.mu_s, grid.quad_mu.shape[1], axis=0)
    return ray_r, ray_mu, ray_mu < horizon, ray_mu_s, np.cos(grid.azimuth_rad)


def ground_irradiance(grid, radiance):
    """E(μ_s) (n_s, W) = Σ L(R, μ_s, ω) μ dω over the upper hemisphere at the ground node."""
    n_q = grid.quad_mu.shape[1]
    up = grid.quad_mu[0] > 0
    weights = (grid.quad_mu[0] * grid.quad_weights[0])[up]
    ground = radiance.reshape((grid.size.altitudes, n_q) + radiance.shape[1:])[0][up]   # (q, n_s, n_φ, W)
    return np.einsum("q,qsfw,f->sw", weights, ground, grid.azimuth_weights)


def convolve(grid, matrices, radiance):
    """C (S, n_r, n_θ, n_φ, n_s, W) = phase matrix · L per radius."""
    n_r, n_q = grid.size.altitudes, grid.quad_mu.shape[1]
    _, n_s, n_phi, w = radiance.shape
    field = radiance.reshape(n_r, n_q, n_s, n_phi, w).transpose(0, 1, 3, 2, 4).reshape(n_r, n_q * n_phi, n_s * w)
    result = np.matmul(matrices, field[None])                            # (S, n_r, n_θ·n_φ, n_s·W)
    return result.reshape(matrices.shape[0], n_r, grid.size.view_zenith, n_phi, n_s, w)


def compute(optics, lut, transport, size=ms_grid.TableSize(), max_order=DEFAULT_MAX_ORDER,
            tolerance=DEFAULT_TOLERANCE, tail=True, progress=None):
    """The :class:`AccurateTables` of ``optics``; ``transport(rays..., source, steps)`` marches.

    ``transport`` is :func:`kernels.sky.ms_transport.transport_numpy` or the C equivalent
    (same signature); ``progress(order)`` is called after each order.
    """
    if int(max_order) < 2:
        raise ValueError(f"max_order: must be >= 2, got {max_order}")
    if not (float(tolerance) >= 0):
        raise ValueError(f"tolerance: must be >= 0, got {tolerance}")
    grid = ms_grid.make_grid(optics.planet_radius_m, optics.top_radius_m, size)
    albedo = ms_transport.ground_albedo_spectrum(optics)
    matrices = phase_matrices(grid, optics.phases)
    ray_r, ray_mu, hits, ray_mu_s, cos_phi = grid_rays(grid)
    sun = ms_transport.Source("sun", ground_albedo=albedo, lut=lut, phases=optics.phases)
    radiance = transport(optics, ray_r, ray_mu, hits, ray_mu_s, cos_phi, sun, size.steps)
    previous_ground = ground_irradiance(grid, radiance)
    ground_total = previous_ground.copy()
    ground_norms = [np.abs(previous_ground).sum(axis=0)]
    total = None
    order_norms = []
    previous_node_norm = None
    total_node_norm = 0.0
    order = 1
    while True:
        order += 1
        scattering = convolve(grid, matrices, radiance)                  # C⁽ⁿ⁾, n = order
        if total is None:
            total = scattering.copy()
        else:
            total += scattering
        node_norm = _node_norms(scattering)                              # C ≥ 0: norms add up
        total_node_norm = total_node_norm + node_norm
        order_norms.append(node_norm.sum(axis=0))
        if progress is not None:
            progress(order)
        added = float(np.max(order_norms[-1] / np.maximum(total_node_norm.sum(axis=0), 1e-300)))
        if order >= int(max_order) or added < float(tolerance):
            break
        previous_node_norm = node_norm
        normalised, log_scale = ms_grid.normalise(scattering)
        source = ms_transport.Source("table", ground_albedo=albedo, tables=normalised, table_log_scale=log_scale,
                                     grid=grid, ground_nodes_rad=grid.sun_zenith_rad[0],
                                     ground_irradiance=previous_ground)
        radiance = transport(optics, ray_r, ray_mu, hits, ray_mu_s, cos_phi, source, size.steps)
        before = previous_ground
        previous_ground = ground_irradiance(grid, radiance)
        ground_total += previous_ground
        ground_norms.append(np.abs(previous_ground).sum(axis=0))
    if tail and previous_node_norm is not None:
        # The orders fall geometrically once the field has settled into the transport
        # operator's leading eigenmode, so the orders not computed sum to C⁽ᴺ⁾·q/(1 − q),
        # q = ‖C⁽ᴺ⁾‖/‖C⁽ᴺ⁻¹⁾‖ per sun-zenith node and wavelength (the 1/(1 − f) series of
        # Hillaire 2020 eq. 9, with the ratio measured instead of modelled).
        total += scattering * _tail_factor(node_norm, previous_node_norm)
        if len(ground_norms) > 1:
            ground_total += previous_ground * _tail_factor(np.abs(previous_ground), np.abs(before))
    normalised, log_scale = ms_grid.normalise(total)
    return AccurateTables(grid, optics.wavelengths_nm.copy(), normalised, log_scale, ground_total,
                          np.array(order_norms), np.array(ground_norms), order)


def _node_norms(tables):
    """L1 norm (n_s, W) of C tables (S, n_r, n_θ, n_φ, n_s, W) per sun-zenith node and wavelength."""
    return np.abs(tables).sum(axis=(0, 1, 2, 3))


def _tail_factor(norm, previous_norm, limit=MAX_TAIL_RATIO):
    """q/(1 − q) with q = norm/previous (0 where undefined, q capped at ``limit``)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(previous_norm > 0, norm / np.where(previous_norm > 0, previous_norm, 1.0), 0.0)
    ratio = np.clip(ratio, 0.0, limit)
    return ratio / (1.0 - ratio)


def gather_source(tables, optics):
    """The transport source that adds the tables' multiple scattering to a view ray."""
    return ms_transport.Source("table", ground_albedo=ms_transport.ground_albedo_spectrum(optics),
                               tables=tables.scattering_ms, table_log_scale=tables.log_scale,
                               grid=tables.grid, ground_nodes_rad=tables.grid.sun_zenith_rad[0],
                               ground_irradiance=tables.ground_irradiance, tables_finite=True)
