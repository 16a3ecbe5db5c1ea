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
only on the phases and the grid, not on wavelengths, and are cached.  They depend on the
azimuths only through φ − φ′, so the product is done per azimuthal Fourier mode
(:class:`PhaseOperator`): 5 CPU s of dense products per 32-wavelength table (28 sun offsets)
became ≈ 2 CPU s (docs/BENCHMARKS.md).
"""
import collections
import dataclasses
import threading

import numpy as np

from . import ms_grid, ms_transport, native

PHASE_SUBSAMPLES = 3
DEFAULT_MAX_ORDER = 6    # + the geometric tail: within 0.04 % of 8 orders, 4 are 0.4–0.8 % off (docs/TRADEOFFS.md)
DEFAULT_TOLERANCE = 1e-3
MAX_TAIL_RATIO = 0.9
CONVOLVE_GROUP = 4          # radii per group of convolve's products (its temporaries' size)

_PHASE_CACHE = collections.OrderedDict()
_PHASE_LOCK = threading.Lock()


@dataclasses.dataclass
class AccurateTables:
    """The accurate multiple-scattering tables of one atmosphere and wavelength set."""

    grid: ms_grid.Grid
    wavelengths_nm: np.ndarray
    scattering_ms: np.ndarray      # C_ms/g (S, n_r, n_θ, n_φ, n_s, W), normalised (scale_of)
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


@dataclasses.dataclass(frozen=True)
class PhaseOperator:
    """The phase matrices of one grid in azimuthal Fourier form (:func:`phase_operator`).

    Unfolded onto the full circle, the azimuth nodes are N = 2(n_φ − 1) uniform points and
    a matrix entry depends on the azimuths only through φ − φ′: the product with a field is
    a circular convolution in azimuth, diagonal in the discrete Fourier basis (the
    azimuthal-mode decomposition of the discrete-ordinates method, Chandrasekhar 1960 §48;
    Stamnes et al. 1988 §2).  The field and the kernel are even in φ, so the transform is
    real: a cosine sum over the n_φ modes m (a DCT-I).  The two end cells (φ′ = 0 and π) are
    half cells, averaged over their own sub-samples, and enter through a kernel of their own.
    """

    modes: np.ndarray          # (n_r, n_φ, S, n_θ, 2·n_q): per mode m [interior cells' K̂ | end cells' K̂]
    row_scale: np.ndarray      # (S, n_r, n_θ, n_φ): 1 / row sum of the cell-averaged matrix
    column_sums: np.ndarray    # (S, n_r, n_q, n_φ): Σ over rows (θ, φ) of the row-normalised matrix
    forward: np.ndarray        # (2·n_φ, n_φ): field nodes j -> [interior modes; end modes]
    inverse: np.ndarray        # (n_φ, n_φ): modes m -> azimuth nodes l


def _azimuth_transforms(count):
    """The real DFT of an even function on N = 2(count − 1) circle nodes from its values at
    the ``count`` nodes of [0, π]: f̂[m] = Σ_j c_j f[j] cos(π j m/(count − 1)) with c_j = 1 at
    the ends and 2 between, split into (interior, end) node parts, and its inverse
    f[l] = Σ_m c_m f̂[m] cos(π l m/(count − 1)) / N."""
    n = int(count) - 1
    cosine = np.cos(np.pi * np.outer(np.arange(count), np.arange(count)) / n)
    cosine[:, -1] = (-1.0) ** np.arange(count)                                      # cos(π m), exactly
    cosine[-1, :] = cosine[:, -1]
    interior = 2.0 * cosine
    interior[:, [0, -1]] = 0.0
    end = np.zeros_like(cosine)
    end[:, [0, -1]] = cosine[:, [0, -1]]
    weights = np.full(count, 2.0)
    weights[[0, -1]] = 1.0
    return interior, end, cosine * weights[None, :] / (2.0 * n)


def phase_operator(grid, phases, subsamples=PHASE_SUBSAMPLES):
    """The cell-averaged, row-normalised phase matrices of ``grid`` as a :class:`PhaseOperator` (cached).

    The kernel K(θ, q, Δφ) is the phase function averaged over the incident cell q (its
    ``subsamples`` μ sub-points) and over an azimuth cell centred Δφ from the outgoing
    direction: for the interior cells a full cell of ``subsamples`` points, for the end cells
    (φ′ = 0, π) their two halves ±φ, ``subsamples`` points each.  K is even in Δφ, so it is
    evaluated at the n_φ differences 0, π/(n_φ − 1), ..., π only.
    """
    key = (grid.planet_radius_m, grid.top_radius_m, grid.size, tuple(phases), int(subsamples))
    with _PHASE_LOCK:
        if key in _PHASE_CACHE:
            _PHASE_CACHE.move_to_end(key)
            return _PHASE_CACHE[key]
    n = int(subsamples)
    n_phi, n_theta, n_q = grid.size.azimuth, grid.size.view_zenith, grid.quad_mu.shape[1]
    frac = (np.arange(n) + 0.5) / n
    mu_out = np.cos(grid.view_zenith_rad)
    sin_out = np.sqrt(np.maximum(0.0, 1.0 - mu_out ** 2))
    half = 0.5 * np.pi / (n_phi - 1)
    difference = np.arange(n_phi) * (2.0 * half)                                   # Δφ = φ_l − φ′ node
    # Sub-sample offsets from the cell's node and their widths: interior cells [−half, half],
    # end cells the two halves [0, half] and [−half, 0].
    cells = ((-half + 2.0 * half * frac, 2.0 * half / n), (np.concatenate([half * frac, -half * frac]), half / n))
    cos_difference = [np.cos(difference[:, None] - offsets[None, :]) for offsets, _ in cells]   # (n_φ, sub)
    interior, end, inverse = _azimuth_transforms(n_phi)
    full = interior + end
    modes = np.empty((grid.size.altitudes, n_phi, len(phases), n_theta, 2 * n_q))
    row_scale = np.empty((len(phases), grid.size.altitudes, n_theta, n_phi))
    column_sums = np.empty((len(phases), grid.size.altitudes, n_q, n_phi))
    # Dense matrix entry (l, l′) from the kernel's folded index: interior columns
    # K(l − l′) + K(l + l′), end columns K_end(l − l′) (indices mod N folded onto [0, n_φ − 1]).
    nodes = np.arange(n_phi)
    period = 2 * (n_phi - 1)
    fold = lambda k: np.minimum(k % period, period - k % period)                    # noqa: E731
    minus, plus = fold(nodes[:, None] - nodes[None, :]), fold(nodes[:, None] + nodes[None, :])
    for i in range(grid.size.altitudes):
        edges = grid.quad_edges[i]
        mu_sub = edges[:-1, None] + np.diff(edges)[:, None] * frac[None, :]         # (n_q, n)
        mu_width = np.diff(edges) / n
        sin_sub = np.sqrt(np.maximum(0.0, 1.0 - mu_sub ** 2))
        base = mu_out[:, None, None, None, None] * mu_sub[None, :, :, None, None]   # (θ, q, μ sub, Δφ, φ sub)
        cross = sin_out[:, None, None, None, None] * sin_sub[None, :, :, None, None]
        cos_theta = [np.clip(base + cross * c[None, None, None], -1.0, 1.0) for c in cos_difference]
        for s, phase in enumerate(phases):
            # K (θ, q, Δφ) of the interior and the end cells
            kernels = [np.einsum("tqbkp,q->tqk", phase(c), mu_width) * width for c, (_, width) in zip(cos_theta, cells)]
            k_int, k_end = kernels
            modes[i, :, s] = np.concatenate([k_int @ full.T, k_end @ full.T], axis=1).transpose(2, 0, 1)
            dense = np.empty((n_theta, n_q, n_phi, n_phi))                           # (θ, q, l, l′)
            dense[..., 1:-1] = k_int[:, :, minus[:, 1:-1]] + k_int[:, :, plus[:, 1:-1]]
            dense[..., [0, -1]] = k_end[:, :, minus[:, [0, -1]]]
            rows = dense.sum(axis=(1, 3))                                             # (θ, l)
            row_scale[s, i] = 1.0 / rows
            column_sums[s, i] = np.einsum("tqlj,tl->qj", dense, row_scale[s, i])
    out = PhaseOperator(modes, row_scale, column_sums, np.concatenate([interior, end]), inverse)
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


def column_sums(grid, operator, radiance):
    """Σ over species, directions (θ, φ) of C = phase matrix · L, per radius, sun node and
    wavelength (n_r, n_s, W), from the matrices' column sums (no table made)."""
    n_r, n_q = grid.size.altitudes, grid.quad_mu.shape[1]
    field = radiance.reshape((n_r, n_q) + radiance.shape[1:])                      # (r, q, s, φ, W)
    return np.einsum("rqj,rqsjw->rsw", operator.column_sums.sum(axis=0), field, optimize=True)


def scale_of(sums, operator):
    """The tables' scale g (n_r, n_s): the mean of C over species, θ, φ and wavelengths at each
    (altitude, u) node, floored at 1e-300, from :func:`column_sums` (the tables are stored as
    C/g with log g, since C falls by orders of magnitude into the Earth's shadow)."""
    species, _, n_theta, n_phi = operator.row_scale.shape
    return np.maximum(sums.sum(axis=2) / (species * n_theta * n_phi * sums.shape[2]), 1e-300)


def convolve(grid, operator, radiance, column_scale=None):
    """C (S, n_r, n_θ, n_φ, n_s, W) = phase matrix · L per radius, per azimuthal mode
    (:class:`PhaseOperator`); ``column_scale`` (n_r, n_s) multiplies L first (C is linear in L)."""
    n_r, n_q = grid.size.altitudes, grid.quad_mu.shape[1]
    _, n_s, n_phi, w = radiance.shape
    _, _, species, n_theta, _ = operator.modes.shape
    by_radius = radiance.reshape(n_r, n_q, n_s, n_phi, w)
    out = np.empty((species, n_r, n_theta, n_phi, n_s, w))

    def group(radii):
        # Few large products (the small ones pay the BLAS threads' start-up each); NumPy
        # releases the GIL in each, so the threads' groups run in parallel.
        count = len(range(n_r)[radii])
        field = np.empty((n_phi, count, n_q, n_s, w))                                 # (φ′, r, q, s, W)
        source = by_radius[radii].transpose(3, 0, 1, 2, 4)
        if column_scale is None:
            field[...] = source
        else:
            np.multiply(source, column_scale[None, radii, None, :, None], out=field)
        spectrum = operator.forward @ field.reshape(n_phi, -1)                        # ([int|end] m, r, q, X)
        spectrum = spectrum.reshape(2, n_phi, count, n_q, n_s * w).transpose(2, 1, 0, 3, 4)
        spectrum = np.ascontiguousarray(spectrum).reshape(count, n_phi, 2 * n_q, n_s * w)  # (r, m, [int|end] q, X)
        per_mode = np.matmul(operator.modes[radii].reshape(count, n_phi, species * n_theta, 2 * n_q), spectrum)
        per_azimuth = np.matmul(operator.inverse, per_mode.reshape(count, n_phi, -1))  # (r, l, S·θ·X)
        per_azimuth = per_azimuth.reshape(count, n_phi, species, n_theta, n_s, w).transpose(2, 0, 3, 1, 4, 5)
        np.multiply(per_azimuth, operator.row_scale[:, radii, :, :, None, None], out=out[:, radii])

    def part(begin, stride):
        # The radii begin, begin + stride, ... in groups of CONVOLVE_GROUP: the temporaries
        # (about four tables' worth per radius) stay a fraction of the tables.
        mine = range(begin, n_r, stride)
        for k in range(0, len(mine), CONVOLVE_GROUP):
            group(slice(mine[k], mine[min(k + CONVOLVE_GROUP, len(mine)) - 1] + 1, stride))

    native._run_split(part, n_r)
    return out


def compute(optics, lut, transport, size=ms_grid.TableSize(), max_order=DEFAULT_MAX_ORDER,
            tolerance=DEFAULT_TOLERANCE, tail=True, progress=None):
    """The :class:`AccurateTables` of ``optics``; ``transport(rays..., source, steps)`` marches.

    ``transport`` is :func:`kernels.sky.ms_transport.transport_numpy` or the C equivalent
    (same signature); ``progress(order)`` is called after each order.

    C is linear in L, so the sum of the orders is one product with the sum of the fields,
    C_ms = P·(L⁽¹⁾ + … + L⁽ᴺ⁻¹⁾ + tail), and each order's norms and scale come from the
    matrices' column sums: only the orders the next transport reads are made as tables,
    already normalised (the product with L scaled by 1/g).
    """
    if int(max_order) < 2:
        raise ValueError(f"max_order: must be >= 2, got {max_order}")
    if not (float(tolerance) >= 0):
        raise ValueError(f"tolerance: must be >= 0, got {tolerance}")
    grid = ms_grid.make_grid(optics.planet_radius_m, optics.top_radius_m, size)
    albedo = ms_transport.ground_albedo_spectrum(optics)
    operator = phase_operator(grid, optics.phases)
    ray_r, ray_mu, hits, ray_mu_s, cos_phi = grid_rays(grid)
    sun = ms_transport.Source("sun", ground_albedo=albedo, lut=lut, phases=optics.phases)
    radiance = transport(optics, ray_r, ray_mu, hits, ray_mu_s, cos_phi, sun, size.steps)
    field_total = radiance.copy()                                       # Σ L⁽ⁿ⁾, n < the last order
    previous_ground = ground_irradiance(grid, radiance)
    ground_total = previous_ground.copy()
    ground_norms = [np.abs(previous_ground).sum(axis=0)]
    order_norms = []
    previous_node_norm = None
    total_node_norm = 0.0
    order = 1
    while True:
        order += 1                                                       # C⁽ⁿ⁾ = P·L⁽ⁿ⁻¹⁾, n = order
        sums = column_sums(grid, operator, radiance)                    # (r, s, W); C ≥ 0: L1 norms
        node_norm = sums.sum(axis=0)
        total_node_norm = total_node_norm + node_norm
        order_norms.append(node_norm.sum(axis=0))
        if progress is not None:
            progress(order)
        added = float(np.max(order_norms[-1] / np.maximum(total_node_norm.sum(axis=0), 1e-300)))
        if order >= int(max_order) or added < float(tolerance):
            break
        previous_node_norm = node_norm
        scale = scale_of(sums, operator)
        normalised = convolve(grid, operator, radiance, 1.0 / scale)
        source = ms_transport.Source("table", ground_albedo=albedo, tables=normalised, table_log_scale=np.log(scale),
                                     grid=grid, ground_nodes_rad=grid.sun_zenith_rad[0],
                                     ground_irradiance=previous_ground)
        radiance = transport(optics, ray_r, ray_mu, hits, ray_mu_s, cos_phi, source, size.steps)
        field_total += radiance
        before = previous_ground
        previous_ground = ground_irradiance(grid, radiance)
        ground_total += previous_ground
        ground_norms.append(np.abs(previous_ground).sum(axis=0))
    if tail and previous_node_norm is not None:
        # The orders fall geometrically once the field has settled into the transport
        # operator's leading eigenmode, so the orders not computed sum to C⁽ᴺ⁾·q/(1 − q),
        # q = ‖C⁽ᴺ⁾‖/‖C⁽ᴺ⁻¹⁾‖ per sun-zenith node and wavelength (the 1/(1 − f) series of
        # Hillaire 2020 eq. 9, with the ratio measured instead of modelled).
        field_total += radiance * _tail_factor(node_norm, previous_node_norm)[None, :, None, :]
        if len(ground_norms) > 1:
            ground_total += previous_ground * _tail_factor(np.abs(previous_ground), np.abs(before))
    scale = scale_of(column_sums(grid, operator, field_total), operator)
    normalised = convolve(grid, operator, field_total, 1.0 / scale)
    return AccurateTables(grid, optics.wavelengths_nm.copy(), normalised, np.log(scale), ground_total,
                          np.array(order_norms), np.array(ground_norms), order)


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
