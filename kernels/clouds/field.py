"""From a cloud description to extinction σt (m⁻¹) at world points: the NumPy reference.

The density model (the seed project's, after Ebert et al., *Texturing & Modeling*, 3rd
ed., ch. 8 "volumetric cloud modeling with implicit functions"; documented in full in
docs/NUMERICS.md, "Clouds"):

1. warp:    p' = p + d(p)                                     (:mod:`.warp`, |d_i| ≤ A)
2. field:   F(p') = Σᵢ ± sᵢ·max(0, 1 − |Dᵢ(p')|²/Rᵢ²)³         (Blender ``densfunc``)
3. detail:  N(p') = (1 − b)·clip(½ + c·fBm(p'/λ_d)/Σgainᵏ, 0, 1) + b·billows(p'/λ_b) ∈ [0, 1]
4. erosion: F_e = F − e·T·(1 − N)           (eats the edge where F ≈ T, spares the core)
5. σt(p) = σt_max · (1 − exp(−max(0, F_e − T)/w)) · (1 − m·(1 − N))

T is the metaball threshold (the visible surface is F = T, as in Blender), w the edge
softness (field units): σt rises from 0 at the surface with e-folding w of the field and
saturates at σt_max in the core ("densest at the centre with a smooth exponential falloff
toward the edge").  Without noise (e = m = A = 0) σt is a non-decreasing function of F,
so it is maximal at an isolated ball's centre and falls monotonically along any radius;
it is exactly 0 wherever F ≤ T, in particular outside every element's influence.
Values below ``prune_tolerance_per_m`` are set to exactly 0 (they become background).
"""
from __future__ import annotations

import numpy as np

from . import noise, warp
from .description import CloudDescription

FBM_CONTRAST = 1.5
"""c in step 3: the normalised fBm has a standard deviation of about 0.2 (6 octaves,
gain ½), so ½ + 1.5·fBm spans most of [0, 1] before clipping."""

PRUNE_TOLERANCE_FRACTION = 1e-5
"""σt below 1e-5·σt_max is stored as background 0: with σt_max = 0.05 m⁻¹ that is
5e-7 m⁻¹, an optical depth of 5e-4 over a kilometre, invisible."""

FBM_STREAM = 100
WORLEY_STREAM = 200


def prune_tolerance_per_m(description: CloudDescription) -> float:
    """Absolute σt (m⁻¹) below which voxels are background (also the VDB prune tolerance)."""
    return PRUNE_TOLERANCE_FRACTION * description.medium.sigma_t_max_per_m


def metaball_field(elements, points_m: np.ndarray) -> np.ndarray:
    """F = Σ signed element fields at world points (..., 3), summed in element order."""
    points_m = np.asarray(points_m, dtype=np.float64)
    total = np.zeros(points_m.shape[:-1])
    for element in elements:
        total = total + element.field(points_m)
    return total


def detail_noise(description: CloudDescription, points_m: np.ndarray, seed: int) -> np.ndarray:
    """N(p) ∈ [0, 1] (step 3) at world points (..., 3) in metres."""
    settings = description.noise
    points_m = np.asarray(points_m, dtype=np.float64)
    if settings.octaves > 0:
        amplitude_sum = sum(settings.gain ** k for k in range(settings.octaves))
        fbm = noise.fbm_gradient(points_m / settings.detail_wavelength_m, seed, settings.octaves,
                                 settings.lacunarity, settings.gain, FBM_STREAM)
        smooth = np.clip(0.5 + FBM_CONTRAST * fbm / amplitude_sum, 0.0, 1.0)
    else:
        smooth = np.full(points_m.shape[:-1], 0.5)
    if settings.billow_mix > 0.0:
        billows = noise.fbm_billows(points_m / settings.worley_wavelength_m, seed,
                                    settings.worley_octaves, settings.lacunarity, settings.gain,
                                    WORLEY_STREAM)
        return (1.0 - settings.billow_mix) * smooth + settings.billow_mix * billows
    return smooth


def warped_points_m(description: CloudDescription, points_m: np.ndarray, seed: int) -> np.ndarray:
    """p' = p + d(p) (step 1)."""
    s = description.noise
    points_m = np.asarray(points_m, dtype=np.float64)
    if s.warp_amplitude_m == 0.0 or s.warp_octaves == 0:
        return points_m
    return points_m + warp.displacement_m(points_m, seed, s.warp_amplitude_m, s.warp_wavelength_m,
                                          s.warp_octaves, s.lacunarity, s.gain)


def density_from_field(field_value, detail, description: CloudDescription) -> np.ndarray:
    """Steps 4–5: σt (m⁻¹) from the field F and detail N (arrays of the same shape)."""
    s = description.noise
    threshold = description.threshold
    eroded = field_value - s.erosion * threshold * (1.0 - detail)
    inside = np.maximum(0.0, eroded - threshold)
    # −expm1(−x) = 1 − e^(−x) without cancellation for the faint edge (x ≪ 1).
    sigma = description.medium.sigma_t_max_per_m * -np.expm1(-inside / description.edge_softness)
    sigma = sigma * (1.0 - s.density_modulation * (1.0 - detail))
    return sigma


def sigma_t_per_m(description: CloudDescription, points_m: np.ndarray, seed: int = 0,
                  elements=None) -> np.ndarray:
    """σt (m⁻¹, float64) at world points (..., 3) in metres: the NumPy reference.

    ``elements`` restricts the sum to a subset (the ones whose influence reaches a brick;
    the others contribute exactly 0, so the result is the same)."""
    points_m = np.asarray(points_m, dtype=np.float64)
    warped = warped_points_m(description, points_m, seed)
    field_value = metaball_field(description.elements if elements is None else elements, warped)
    if description.noise.uses_detail:
        # Detail only where it can matter: erosion and modulation only lower σt, so where
        # the field is already at or below the threshold σt is 0 whatever N is.
        detail = np.full(field_value.shape, 1.0)
        live = field_value > description.threshold
        if np.any(live):
            detail[live] = detail_noise(description, warped[live], seed)
    else:
        detail = np.ones(field_value.shape)
    sigma = density_from_field(field_value, detail, description)
    sigma[sigma < prune_tolerance_per_m(description)] = 0.0
    return sigma
