"""The camera's aerial-perspective table: view direction × distance froxels, and its shells.

Precomputed once per camera and sun, in the manner of Hillaire 2020 (§5.3, the "camera
volume" froxels), with our own parameterisation of the direction:

* latitude rows l = sign(2v − 1)·(2v − 1)²·π/2 for v = i/(V − 1) (Hillaire 2020's sky-view
  mapping, eq. in §5.2: rows crowd toward the horizon, where the path's density changes
  fastest with elevation);
* relative azimuth columns Δφ = π·j/(A − 1) ∈ [0, π] (horizontal homogeneity makes the air
  symmetric about the sun's vertical plane, as in kernels/sky/table.py);
* distance nodes d_k = D·(k/K)^p, k = 0 … K, p = 2.5 (dense near the camera, like Hillaire's
  quadratic slice distribution; steep rays rise through the dense air there), D the
  farthest distance the scene needs.

Each node holds, from :func:`kernels.sky.aerial.march`, the cumulative RGB transmittance
and the cumulative in-scatter of every scattering species *without its phase* (plus the
multiple-scattering part); a lookup multiplies each species by its exact phase
Pₛ(cos γ) of the looked-up direction, so the aerosol forward peak costs no table resolution.

Between distance nodes the air is treated as homogeneous "shells": shell k (d_k … d_{k+1})
has, per direction node, the extinction σ_k = −ln(T_{k+1}/T_k)/Δ_k and the emission
ε_k = σ_k·S_k/(1 − e^{−σ_k Δ_k}), S_k = (L_{k+1} − L_k)/T_k the shell's in-scatter seen
from its front (:meth:`AerialTable.shell_coefficients`).  The exact homogeneous-slab
integral L = ε/σ·(1 − e^{−σx}) then reproduces the table at every node and interpolates
exponentially between them.  :meth:`AerialTable.lookup` evaluates that interpolation from
the two bilinearly interpolated nodes around a distance — the arithmetic skyaddon's Cycles
compositor does, so lookup and render agree and the table's interpolation error is
measured once, here, against :func:`kernels.sky.aerial.aerial_perspective`
(tests/test_aerial_table.py, docs/NUMERICS.md).
"""
import dataclasses
import math

import numpy as np

from .. import spectra
from . import aerial, geometry, ms_grid, optical_depth
from .optics import build_optics
from .radiance import check_altitude, check_directions

# Defaults from the interpolation error measured against the exact segment integral
# (docs/NUMERICS.md "Aerial perspective"): ≤ 0.9 % of the composite T·L + L_in for objects
# up to 4 km high and 35 km away, suns at 3° and 30°.
DEFAULT_ROWS = 96            # latitude nodes
# Relative-azimuth nodes: the multiple-scattering source is interpolated linearly between its
# own azimuth nodes, uniform on [0, π] (kernels.sky.ms_grid), so it bends on them; columns
# halfway between them as well as on them (2·(n − 1) + 1: 33 for the default 17 nodes, 5.6°
# apart) interpolate it on its own kinks (with 13 nodes, 24 columns, 7.8° apart, put a 3°
# sunset 4.9 % off, 25 columns 0.4 %: docs/NUMERICS.md).
DEFAULT_COLUMNS = 2 * (ms_grid.TableSize().azimuth - 1) + 1
DEFAULT_SHELLS = 24          # distance nodes after the camera
DEFAULT_DISTANCE_EXPONENT = 2.5   # d_k = D·(k/K)^p
DEFAULT_STEPS_PER_SHELL = 2  # march segments per shell on top of the node distances
MIN_TRANSMITTANCE = 1e-12    # below this nothing behind is visible: the shell is left empty


def latitude_of(v):
    """Latitude (rad) of table coordinate v ∈ [0, 1] (0.5 = horizon)."""
    w = 2.0 * np.asarray(v, dtype=np.float64) - 1.0
    return np.sign(w) * w * w * (0.5 * np.pi)


def v_of(latitude_rad):
    """Table coordinate v ∈ [0, 1] of a latitude (inverse of :func:`latitude_of`)."""
    latitude = np.clip(np.asarray(latitude_rad, dtype=np.float64), -0.5 * np.pi, 0.5 * np.pi)
    return 0.5 + 0.5 * np.sign(latitude) * np.sqrt(np.abs(latitude) / (0.5 * np.pi))


def direction_coordinates(directions, sun_dir):
    """(v, u) ∈ [0, 1]² of unit directions (N, 3): latitude row and relative azimuth / π."""
    latitude = np.arcsin(np.clip(directions[:, 2], -1.0, 1.0))
    phi = np.arctan2(directions[:, 1], directions[:, 0])
    phi_sun = math.atan2(sun_dir[1], sun_dir[0])
    delta = np.abs(np.mod(phi - phi_sun + np.pi, 2.0 * np.pi) - np.pi)
    return v_of(latitude), np.clip(delta / np.pi, 0.0, 1.0)


def slab_factor(sigma, length):
    """(1 − e^{−σx})/σ, → x as σ → 0 (the homogeneous-slab in-scatter per unit emission)."""
    tau = sigma * length
    safe = np.where(tau > 1e-12, sigma, 1.0)
    return np.where(tau > 1e-12, -np.expm1(-tau) / safe, length)


@dataclasses.dataclass(frozen=True)
class AerialTable:
    """Cumulative RGB transmittance and phase-free in-scatter on (rows, columns, distances)."""

    altitude_m: float
    sun_dir: np.ndarray               # (3,)
    distances_m: np.ndarray           # (K+1,) 0 … D
    transmittance_rgb: np.ndarray     # (V, A, K+1, 3)
    parts_rgb: np.ndarray             # (V, A, K+1, P, 3): species without phase (+ multiple scattering)
    phases: tuple                     # (S,) PhaseFunction of the first S parts
    working_space: str
    multiple_scattering: str = "off"

    @property
    def shape(self):
        rows, columns, nodes = self.transmittance_rgb.shape[:3]
        return rows, columns, nodes - 1

    @property
    def max_distance_m(self):
        return float(self.distances_m[-1])

    def optical_depth_rgb(self):
        """−ln T_rgb at the nodes (V, A, K+1, 3), capped where T underflows."""
        return -np.log(np.maximum(self.transmittance_rgb, 1e-30))

    def node_directions(self):
        """Unit directions (V, A, 3) of the table nodes (world frame, +Z up)."""
        rows, columns, _ = self.shape
        latitude = latitude_of(np.linspace(0.0, 1.0, rows))[:, None]
        phi = math.atan2(self.sun_dir[1], self.sun_dir[0]) + np.linspace(0.0, np.pi, columns)[None, :]
        return np.stack(np.broadcast_arrays(np.cos(latitude) * np.cos(phi), np.cos(latitude) * np.sin(phi),
                                            np.sin(latitude) + 0.0 * phi), axis=-1)

    def shell_coefficients(self):
        """(σ (V, A, K, 3) m⁻¹, ε (V, A, K, P, 3) W·m⁻³·sr⁻¹ phase-free) of the homogeneous shells."""
        lengths = np.diff(self.distances_m)                                   # (K,)
        front = np.maximum(self.transmittance_rgb[:, :, :-1], MIN_TRANSMITTANCE)
        back = np.maximum(self.transmittance_rgb[:, :, 1:], 0.0)
        with np.errstate(divide="ignore"):
            tau = np.maximum(-np.log(np.maximum(back / front, 1e-300)), 0.0)
        tau = np.minimum(tau, 700.0)
        sigma = tau / lengths[None, None, :, None]
        visible = (self.transmittance_rgb[:, :, :-1] > MIN_TRANSMITTANCE)[..., None, :]
        inscatter = np.diff(self.parts_rgb, axis=2) / front[..., None, :]    # S_k (V, A, K, P, 3)
        emission = np.where(visible, inscatter / slab_factor(sigma, lengths[None, None, :, None])[..., None, :],
                            0.0)
        # ε may be negative in a channel: an RGB channel of a growing spectral in-scatter can
        # fall (the matrix's negative lobes; a deep-red sunset increment has negative blue).
        return sigma, emission

    def node_position(self, distances_m):
        """(shell index k (M,), fraction f ∈ [0, 1] (M,)) of distances: d = d_k + f·(d_{k+1} − d_k);
        beyond the last node k = K − 1, f = 1."""
        nodes = self.distances_m
        k = np.clip(np.searchsorted(nodes, distances_m, side="right") - 1, 0, nodes.size - 2)
        f = np.clip((distances_m - nodes[k]) / (nodes[k + 1] - nodes[k]), 0.0, 1.0)
        return k, f

    def lookup_parts(self, directions, distances_m):
        """(T_rgb (N, M, 3), phase-free in-scatter (N, M, P, 3)) at directions (N, 3) and distances
        (M,): :meth:`lookup` before each species is multiplied by its phase."""
        views = check_directions(directions, "directions")
        distances = aerial.check_distances(distances_m)
        v, u = direction_coordinates(views, self.sun_dir)
        # Optical depth, not T, is interpolated: it is nearly linear in elevation where T is
        # exponential (far rays near the horizon), which halves the error at equal size.
        transmittance = np.exp(-_bilinear(self.optical_depth_rgb(), v, u))   # (N, K+1, 3)
        parts = _bilinear(self.parts_rgb, v, u)                              # (N, K+1, P, 3)
        k, f = self.node_position(distances)
        front, back = transmittance[:, k], transmittance[:, k + 1]           # (N, M, 3)
        ratio = np.where(front > MIN_TRANSMITTANCE, np.minimum(back / np.maximum(front, MIN_TRANSMITTANCE), 1.0),
                         1.0)
        fraction = f[None, :, None]
        power = ratio ** fraction
        weight = np.where(ratio < 1.0 - 1e-7, (1.0 - power) / np.maximum(1.0 - ratio, 1e-300), fraction)
        inscatter = parts[:, k] + (parts[:, k + 1] - parts[:, k]) * weight[:, :, None, :]
        return front * power, inscatter

    def lookup(self, directions, distances_m):
        """(T_rgb (N, M, 3), L_in_rgb (N, M, 3)) at directions (N, 3) and distances (M,).

        Bilinear in (v, Δφ) — of the optical depth −ln T and of the in-scatter — at the two
        distance nodes around d, each species times its phase Pₛ(cos γ); between the nodes
        the homogeneous-shell interpolation: with the node ratio ρ = T_{k+1}/T_k,
        T(d) = T_k·ρ^f and L(d) = L_k + (L_{k+1} − L_k)·(1 − ρ^f)/(1 − ρ) (→ f as ρ → 1), i.e.
        the exact slab integral of a shell with constant σ and ε.  This is the arithmetic of
        skyaddon's compositor; beyond the last node the values are D's.
        """
        views = check_directions(directions, "directions")
        transmittance, parts = self.lookup_parts(views, distances_m)
        cos_gamma = np.clip(views @ self.sun_dir, -1.0, 1.0)
        radiance = parts[:, :, len(self.phases):, :].sum(axis=2)
        for s, phase in enumerate(self.phases):
            radiance = radiance + phase(cos_gamma)[:, None, None] * parts[:, :, s, :]
        return transmittance, radiance

    def slice(self, azimuth_rad, samples=128):
        """The table along one absolute azimuth (rad, atan2(y, x)): T (V, J, 3) and phase-free
        in-scatter (V, J, P, 3) at the table's latitude rows and J distances D·(j/(J − 1))^p
        (uniform in the node coordinate), interpolated as :meth:`lookup_parts` does."""
        rows = self.shape[0]
        latitude = latitude_of(np.linspace(0.0, 1.0, rows))
        directions = np.stack([np.cos(latitude) * math.cos(azimuth_rad), np.cos(latitude) * math.sin(azimuth_rad),
                               np.sin(latitude)], axis=1)
        exponent = math.log(self.distances_m[1] / self.distances_m[-1]) / math.log(1.0 / self.shape[2]) \
            if self.shape[2] > 1 else 1.0
        distances = self.max_distance_m * (np.arange(samples) / (samples - 1)) ** exponent
        return self.lookup_parts(directions, distances)


def _bilinear(array, v, u):
    """Bilinear interpolation of (V, A, ...) at coordinates v, u ∈ [0, 1] → (N, ...)."""
    rows, columns = array.shape[:2]
    fv = np.clip(v, 0.0, 1.0) * (rows - 1)
    fu = np.clip(u, 0.0, 1.0) * (columns - 1)
    i0 = np.minimum(np.floor(fv).astype(np.intp), rows - 2)
    j0 = np.minimum(np.floor(fu).astype(np.intp), columns - 2)
    wv = (fv - i0).reshape((-1,) + (1,) * (array.ndim - 2))
    wu = (fu - j0).reshape((-1,) + (1,) * (array.ndim - 2))
    return ((1 - wv) * ((1 - wu) * array[i0, j0] + wu * array[i0, j0 + 1])
            + wv * ((1 - wu) * array[i0 + 1, j0] + wu * array[i0 + 1, j0 + 1]))


def shell_distances(max_distance_m, shells, exponent=DEFAULT_DISTANCE_EXPONENT):
    """Node distances D·(k/K)^p, k = 0 … K (metres)."""
    return float(max_distance_m) * (np.arange(shells + 1) / shells) ** float(exponent)


def camera_table(atmosphere, wavelengths_nm, camera_altitude_m, sun_dir, max_distance_m, *,
                 rows=DEFAULT_ROWS, columns=DEFAULT_COLUMNS, shells=DEFAULT_SHELLS,
                 steps_per_shell=DEFAULT_STEPS_PER_SHELL, distance_exponent=DEFAULT_DISTANCE_EXPONENT,
                 multiple_scattering=None,
                 working_space="Linear Rec.709", lut_size=optical_depth.DEFAULT_LUT_SIZE,
                 lut_steps=optical_depth.DEFAULT_LUT_STEPS, backend="auto", cache_dir=None):
    """The :class:`AerialTable` of a camera at ``camera_altitude_m`` for distances up to
    ``max_distance_m`` (metres), ``rows`` × ``columns`` direction nodes and ``shells`` shells."""
    from .. import colour_space
    wavelengths = spectra.check_wavelengths_nm(wavelengths_nm)
    altitude = check_altitude(camera_altitude_m)
    sun = geometry.check_unit_vector(sun_dir, "sun_dir")
    far = float(max_distance_m)
    if not (math.isfinite(far) and far > 0):
        raise ValueError(f"max_distance_m: must be finite and > 0 metres, got {max_distance_m!r}")
    for field, value, least in (("rows", rows, 2), ("columns", columns, 2), ("shells", shells, 1),
                                ("steps_per_shell", steps_per_shell, 1)):
        if int(value) != value or int(value) < least:
            raise ValueError(f"{field}: must be an integer >= {least}, got {value!r}")
    exponent = float(distance_exponent)
    if not (math.isfinite(exponent) and 1.0 <= exponent <= 4.0):
        raise ValueError(f"distance_exponent: must lie in [1, 4], got {distance_exponent!r}")
    colour_space.xyz_to_rgb_matrix(working_space)
    optics = build_optics(atmosphere, wavelengths)
    ms_source = aerial.multiple_scattering_source(optics, multiple_scattering, backend=backend, cache_dir=cache_dir)
    nodes = shell_distances(far, int(shells), exponent)
    table = AerialTable(altitude, sun, nodes, np.zeros((int(rows), int(columns), 1, 3)),
                        np.zeros((int(rows), int(columns), 1, 1, 3)), optics.phases, working_space)
    directions = table.node_directions().reshape(-1, 3)
    transmittance, parts, _ = aerial.segment_integrals(
        optics, optics.planet_radius_m + altitude, directions, nodes, sun,
        steps=int(shells) * int(steps_per_shell), ms_source=ms_source, lut_size=lut_size, lut_steps=lut_steps,
        backend=backend)
    matrix = colour_space.spectral_to_rgb_matrix(wavelengths, working_space)
    shape = (int(rows), int(columns), nodes.size)
    return dataclasses.replace(
        table,
        transmittance_rgb=aerial.rgb_transmittance(transmittance, wavelengths, working_space).reshape(shape + (3,)),
        parts_rgb=(parts @ matrix.T).reshape(shape + (parts.shape[2], 3)),
        multiple_scattering=aerial.ms.settings_from(multiple_scattering).method)
