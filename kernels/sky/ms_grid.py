"""The parameterisation of the multiple-scattering tables: grids, quadrature and lookups.

A horizontally homogeneous spherical atmosphere lit by a distant sun has a radiance field
that depends on four numbers only (Bruneton & Neyret 2008, §4): the radius r of the
point, the cosine μ_s of the sun's zenith angle there, and the view direction in the
local frame, zenith angle θ and azimuth φ ∈ [0, π] measured from the sun's vertical
plane (the field is symmetric in ±φ).  Along a ray from (r, μ) with ν = ω·s the
quantities change as (Bruneton 2017, functions.glsl, GetScattering's r_d, mu_s_d):

    r(t) = √(r² + 2rμt + t²),  μ(t) = (rμ + t)/r(t),  μ_s(t) = (rμ_s + tν)/r(t),
    cos φ(t) = (ν − μ(t)μ_s(t)) / (√(1 − μ(t)²) √(1 − μ_s(t)²)),  ν constant.

Our own grid (not Bruneton's texture layout):

* altitude nodes h_i = H·(i/(n−1))² (H the atmosphere's thickness): dense near the
  ground, where the radiance field changes fastest;
* the sun in a coordinate that follows the terminator: u = θ_s − θ_h(r), the sun's zenith
  angle past the point's own geometric horizon θ_h(r) = 90° + acos(R/r) (90° at the
  ground, 100° at 100 km).  Sunlight reaching a point grazes the ground at u = 0, so the
  steep fall of the radiance field into the Earth's shadow sits at the same u at every
  altitude; the u nodes on [SUN_OFFSET_MIN_DEG, SUN_OFFSET_MAX_DEG] crowd on that fall and
  on the shadow behind it (:data:`SUN_OFFSET_BUMPS`; measured in docs/NUMERICS.md): 48 by
  default (28 left the low sky of a −4° twilight 3.6 % off and the low suns' skies 0.5–1 %
  darker than the Monte Carlo reference; 48: 1.5 %, within its noise);
* view-zenith nodes θ_k = π/2 + (π/2)·sign(s)|s|^p, s uniform on [−1, 1], p =
  :data:`VIEW_CROWDING` (1, uniform: crowding them at the horizon, p = 2, changed the
  sunset sky's worst pixel by < 0.5 %, docs/NUMERICS.md); 31 by default (25 left a −4°
  twilight's low sky 2.5 % off, 31 2.1 %);
* azimuth nodes φ uniform on [0, π]: 17 by default, because near the horizon of a low sun
  C_s falls steeply with the azimuth from the sun (the aureole, scattered again through the
  aerosol's forward peak): against 33 nodes the worst horizon pixel of a 3° sunset is 4.1 %
  off with 13 nodes and 2.4 % with 17 (at 43° from the sun), 1.9 % with 17 once the bake's
  gather has a column on every node (crowding the nodes toward the sun made it worse;
  docs/NUMERICS.md, bench/sky_ms.py --grid).

The stored quantity is the phase-weighted incident radiance of each scattering species s,
C_s(r, μ_s, θ, φ) = ∫ P_s(ω·ω′) L(r, μ_s, ω′) dω′ (W·m⁻²·sr⁻¹·nm⁻¹), so the scattering
density at a point is J = Σ_s β_s(λ) ρ_s(h) C_s with the *exact* density ρ_s(h) of the
point: C_s is smooth in altitude even where the aerosol density falls by e every 1.2 km.
Tables are laid out (species, altitude, θ, φ, u, wavelength) and stored *normalised*: divided
by a scale g(r, u) (the node's mean over species, directions and wavelengths), whose
logarithm is kept beside them.  Lookups are multilinear in (x_h = √(h/H), θ, φ, u) for the
normalised values and bilinear in (x_h, u) for log g, times exp of the latter: deep in the
Earth's shadow the field falls by orders of magnitude within a few degrees of u, which a
linear interpolation overestimates (measured: the sky of a −10° sun 107 % too bright at
the median with 20 u nodes, docs/NUMERICS.md), while its shape in direction and its colour
change slowly.  Indices are clamped at both ends.

Incident directions (the quadrature of the angular integrals at node r_i): Gauss–Legendre
nodes in μ on [−1, μ_h(r_i)] and [μ_h(r_i), 1] separately, μ_h = −√(1 − (R/r)²) the
ground horizon, so the jump between sky and ground radiance falls on a quadrature
boundary; φ on the azimuth nodes with the trapezoid rule folded onto [0, π] (spectrally
accurate for the periodic integrand).
"""
import dataclasses

import numpy as np

SUN_OFFSET_MIN_DEG = -90.0      # u = θ_s − θ_h(r): from the ground's zenith sun ...
SUN_OFFSET_MAX_DEG = 25.0       # ... to 25° into the shadow: no light worth tabulating beyond
# Node density in u: 1 + Σ crowding·exp(−((u − centre)/width)²) over these bumps (degrees):
# the fall of the direct sunlight at the terminator, and the multiply-scattered light
# fading into the shadow, which lights the sky of a sun below the horizon.
SUN_OFFSET_BUMPS = ((-2.0, 4.0, 6.0), (8.0, 10.0, 2.5))
VIEW_CROWDING = 1.0             # exponent p of the view-zenith nodes (1: uniform; docs/NUMERICS.md)


@dataclasses.dataclass(frozen=True)
class TableSize:
    """Sizes of the accurate multiple-scattering tables and of their quadratures."""

    altitudes: int = 16       # altitude nodes
    sun_zenith: int = 48      # sun nodes (in u = θ_s − θ_h(r)); 28 left a −4° twilight 3.6 % off (docs/NUMERICS.md)
    view_zenith: int = 31     # θ nodes of the C tables
    azimuth: int = 17         # φ nodes on [0, π]
    quadrature: int = 10      # Gauss nodes on each side of the horizon (incident directions)
    steps: int = 16           # march steps per monotone piece of a ray

    def __post_init__(self):
        minimum = {"altitudes": 2, "sun_zenith": 2, "view_zenith": 2, "azimuth": 2, "quadrature": 1,
                   "steps": 1}
        for name, low in minimum.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise ValueError(f"table_size.{name}: expected an integer >= {low}, got {value!r}")

    def as_dict(self):
        return {name: int(getattr(self, name)) for name in
                ("altitudes", "sun_zenith", "view_zenith", "azimuth", "quadrature", "steps")}


def crowded_nodes(count, low_deg, high_deg, bumps):
    """``count`` nodes on [low, high] (degrees) with density 1 + Σ crowding·exp(−((x − c)/w)²)
    over ``bumps`` = ((c, w, crowding), ...)."""
    fine = np.linspace(low_deg, high_deg, 4001)
    density = 1.0 + sum(crowding * np.exp(-((fine - centre) / width) ** 2) for centre, width, crowding in bumps)
    cumulative = np.concatenate([[0.0], np.cumsum(0.5 * (density[1:] + density[:-1]) * np.diff(fine))])
    nodes = np.interp(np.linspace(0.0, cumulative[-1], count), cumulative, fine)
    nodes[0], nodes[-1] = low_deg, high_deg
    return nodes


def signature():
    """The grid constants the tables depend on beyond their sizes (part of their cache key)."""
    return [SUN_OFFSET_MIN_DEG, SUN_OFFSET_MAX_DEG, [list(b) for b in SUN_OFFSET_BUMPS], HORIZON_CROWDING,
            VIEW_CROWDING]


def horizon_zenith_rad(radius_m, planet_radius_m):
    """θ_h(r) = π/2 + acos(R/r): the zenith angle of the point's geometric horizon (radians)."""
    return 0.5 * np.pi + np.arccos(np.clip(planet_radius_m / np.maximum(radius_m, planet_radius_m), -1.0, 1.0))


@dataclasses.dataclass(frozen=True)
class Grid:
    """Nodes of the tables for one atmosphere's radii (metres) and one :class:`TableSize`."""

    planet_radius_m: float
    top_radius_m: float
    size: TableSize
    radii_m: np.ndarray           # (n_r,)
    sun_offset_rad: np.ndarray    # (n_s,) increasing u = θ_s − θ_h(r)
    sun_zenith_rad: np.ndarray    # (n_r, n_s) θ_h(r_i) + u_j
    mu_s: np.ndarray              # (n_r, n_s) cos of the above
    view_zenith_rad: np.ndarray   # (n_θ,) increasing (view_zenith_nodes)
    azimuth_rad: np.ndarray       # (n_φ,)
    azimuth_weights: np.ndarray   # (n_φ,) folded trapezoid weights, sum 2π
    quad_mu: np.ndarray           # (n_r, n_q) incident μ nodes per radius
    quad_weights: np.ndarray      # (n_r, n_q) Gauss weights (sum 2 per radius)
    quad_edges: np.ndarray        # (n_r, n_q + 1) μ cell boundaries (cumulative weights)

    @property
    def thickness_m(self):
        return self.top_radius_m - self.planet_radius_m


def make_grid(planet_radius_m, top_radius_m, size=TableSize()):
    """The :class:`Grid` of ``size`` for the given radii."""
    planet, top = float(planet_radius_m), float(top_radius_m)
    thickness = top - planet
    radii = planet + thickness * np.linspace(0.0, 1.0, size.altitudes) ** 2
    offsets = np.radians(crowded_nodes(size.sun_zenith, SUN_OFFSET_MIN_DEG, SUN_OFFSET_MAX_DEG, SUN_OFFSET_BUMPS))
    sun_zenith = horizon_zenith_rad(radii, planet)[:, None] + offsets[None, :]
    view_zenith = view_zenith_nodes(size.view_zenith)
    azimuth = np.linspace(0.0, np.pi, size.azimuth)
    azimuth_weights = folded_azimuth_weights(size.azimuth)
    quad_mu, quad_w, edges = horizon_quadrature(radii, planet, size.quadrature)
    return Grid(planet, top, size, radii, offsets, sun_zenith, np.cos(sun_zenith), view_zenith, azimuth,
                azimuth_weights, quad_mu, quad_w, edges)


def view_zenith_nodes(count, crowding=None):
    """``count`` increasing view zenith angles (radians) on [0, π] (crowded at π/2 for p > 1, see the module)."""
    power = VIEW_CROWDING if crowding is None else float(crowding)
    s = np.linspace(-1.0, 1.0, int(count))
    nodes = 0.5 * np.pi * (1.0 + np.sign(s) * np.abs(s) ** power)
    nodes[0], nodes[-1] = 0.0, np.pi
    return nodes


HORIZON_CROWDING = 2.0   # exponent p of the incident-direction nodes μ = μ_h ± span·s^p (s Gauss nodes)


def horizon_quadrature(radii_m, planet_radius_m, count, crowding=None):
    """Gauss–Legendre μ nodes, weights and cell edges split at each radius' ground horizon.

    ``count`` nodes on [−1, μ_h] and ``count`` on [μ_h, 1], crowded toward μ_h by the
    substitution μ = μ_h ± span·s^p with s Gauss–Legendre nodes on [0, 1] and p =
    ``crowding`` (default :data:`HORIZON_CROWDING`): near the horizon the incident light
    changes fastest (the long grazing paths; in a twilight sky the only lit air a shadowed
    point sees lies there).  Shapes (n_r, 2·count) for nodes and weights (each row sums to
    2), (n_r, 2·count + 1) for the cell boundaries (the cumulative weights, so each node's
    cell has its weight as measure).
    """
    power = HORIZON_CROWDING if crowding is None else float(crowding)
    gauss_x, gauss_w = np.polynomial.legendre.leggauss(int(count))
    s_nodes, s_weights = 0.5 * (gauss_x + 1.0), 0.5 * gauss_w
    offset = s_nodes ** power                                   # in [0, 1], dense near 0
    jacobian = s_weights * power * s_nodes ** (power - 1.0)     # d(offset) = p s^(p−1) ds
    n = int(count)
    radii = np.atleast_1d(np.asarray(radii_m, dtype=np.float64))
    quad_mu = np.empty((radii.size, 2 * n))
    quad_w = np.empty((radii.size, 2 * n))
    edges = np.empty((radii.size, 2 * n + 1))
    for i, r in enumerate(radii):
        horizon = -np.sqrt(max(0.0, 1.0 - (planet_radius_m / r) ** 2))
        below, above = horizon + 1.0, 1.0 - horizon
        # Lower side ascending toward the horizon, upper side ascending away from it.
        quad_mu[i, :n] = (horizon - below * offset)[::-1]
        quad_w[i, :n] = (below * jacobian)[::-1]
        quad_mu[i, n:] = horizon + above * offset
        quad_w[i, n:] = above * jacobian
        edges[i] = np.concatenate([[-1.0], -1.0 + np.cumsum(quad_w[i])])
        edges[i, n] = horizon
        edges[i, -1] = 1.0
    return quad_mu, quad_w, edges


def folded_azimuth_weights(count):
    """Trapezoid weights (sum 2π) of ``count`` uniform azimuth nodes on [0, π], folded from ±φ."""
    step = np.pi / (int(count) - 1)
    weights = np.full(int(count), 2.0 * step)
    weights[[0, -1]] = step
    return weights


# ----- lookups (the NumPy reference of sky_ms.c's locate/interpolate) --------------------

def _locate_uniform(x, count):
    """(index0, weight) of x ∈ [0, 1] on ``count`` uniform nodes, both ends clamped."""
    f = np.clip(x, 0.0, 1.0) * (count - 1)
    i0 = np.clip(np.floor(f).astype(np.intp), 0, count - 2)
    return i0, np.clip(f - i0, 0.0, 1.0)


def _locate_nodes(x, nodes):
    """(index0, weight) of x on increasing ``nodes``, both ends clamped."""
    i0 = np.clip(np.searchsorted(nodes, x, side="right") - 1, 0, nodes.size - 2)
    span = nodes[i0 + 1] - nodes[i0]
    return i0, np.clip((x - nodes[i0]) / span, 0.0, 1.0)


def locate(grid, radius_m, mu, mu_s, cos_phi):
    """Index/weight pairs of points (r, μ, μ_s, cos φ) in the 4 table dimensions."""
    altitude = np.clip(np.asarray(radius_m, dtype=np.float64) - grid.planet_radius_m, 0.0, grid.thickness_m)
    ir, wr = _locate_uniform(np.sqrt(altitude / grid.thickness_m), grid.size.altitudes)
    offset = np.arccos(np.clip(mu_s, -1.0, 1.0)) - horizon_zenith_rad(radius_m, grid.planet_radius_m)
    js, ws = _locate_nodes(offset, grid.sun_offset_rad)
    kv, wv = _locate_nodes(np.arccos(np.clip(mu, -1.0, 1.0)), grid.view_zenith_rad)
    la, wa = _locate_uniform(np.arccos(np.clip(cos_phi, -1.0, 1.0)) / np.pi, grid.size.azimuth)
    return (ir, wr), (js, ws), (kv, wv), (la, wa)


def interpolate(table, located):
    """Multilinear lookup of ``table`` (n_r, n_θ, n_φ, n_s, W) at located points → (..., W)."""
    (ir, wr), (js, ws), (kv, wv), (la, wa) = located
    out = 0.0
    for dr in (0, 1):
        a = wr if dr else 1.0 - wr
        for ds in (0, 1):
            b = a * (ws if ds else 1.0 - ws)
            for dv in (0, 1):
                c = b * (wv if dv else 1.0 - wv)
                for da in (0, 1):
                    d = c * (wa if da else 1.0 - wa)
                    out = out + d[..., None] * table[ir + dr, kv + dv, la + da, js + ds, :]
    return out


def interpolate_scale(log_scale, located):
    """exp of the bilinear lookup (x_h, u) of ``log_scale`` (n_r, n_s) at located points (...,)."""
    (ir, wr), (js, ws), _, _ = located
    value = ((1 - wr) * ((1 - ws) * log_scale[ir, js] + ws * log_scale[ir, js + 1])
             + wr * ((1 - ws) * log_scale[ir + 1, js] + ws * log_scale[ir + 1, js + 1]))
    return np.exp(value)


def cos_azimuth(mu, mu_s, nu):
    """cos φ of a direction (μ) relative to the sun (μ_s) with ω·s = ν; 1 where undefined."""
    denominator = np.sqrt(np.maximum(0.0, 1.0 - mu * mu) * np.maximum(0.0, 1.0 - mu_s * mu_s))
    with np.errstate(divide="ignore", invalid="ignore"):
        value = np.where(denominator > 1e-12, (nu - mu * mu_s) / np.where(denominator > 1e-12, denominator, 1.0),
                         1.0)
    return np.clip(value, -1.0, 1.0)
