"""Deterministic lattice noises for cloud detail: value, gradient (Perlin) and Worley.

All three are defined on the integer lattice of their (dimensionless) input, hashed with
a stateless 32-bit integer hash so that a seed reproduces the same field everywhere,
in any evaluation order, in NumPy and in C (``kernels/_native/src/clouds.c`` implements
the same arithmetic; tests assert they agree).

* Hash: Wellons' "lowbias32" (C. Wellons, *Prospecting for Hash Functions*, 2018):
  x ^= x>>16; x *= 0x7feb352d; x ^= x>>15; x *= 0x846ca68b; x ^= x>>16, chained over
  (stream, iz, iy, ix) so each lattice cell of each stream gets an independent value.
* Value noise (Ebert et al., *Texturing & Modeling*, 3rd ed., ch. 2): lattice values
  uniform in [−1, 1), blended with the quintic fade of Perlin 2002; the blend weights
  are a convex combination, so the result stays in [−1, 1] exactly.
* Gradient noise: Perlin, "Improving Noise", SIGGRAPH 2002 (16 gradient vectors, the 12
  cube-edge directions plus 4 repeats, quintic fade 6t⁵ − 15t⁴ + 10t³).  Zero at every
  lattice point, zero mean; |n| ≤ √2·√3 by Cauchy–Schwarz (practically |n| ≲ 1).
* Worley cellular noise (S. Worley, "A Cellular Texture Basis Function", SIGGRAPH 1996):
  one feature point per unit cell, jittered uniformly; F1 = distance to the nearest
  feature point among the 27 surrounding cells.  F1 ∈ [0, √3] and is 1-Lipschitz.
* Worley domes: sqrt(max(0, 1 − F1²)), the height of a unit sphere about the nearest
  feature point; their iso-surfaces are unions of spheres, rounded caps meeting in sharp
  creases (the "billowy", cauliflower look of inverted Worley noise that Schneider & Vos
  2015 carve cumulus with), where 1 − F1 gives cones.
* fBm (Musgrave, in Ebert et al., ch. 16): Σₖ gainᵏ · n(lacunarityᵏ · p), one hash
  stream per octave so octaves are statistically independent.
"""
from __future__ import annotations

import numpy as np

MASK32 = np.uint64(0xFFFFFFFF)
STREAM_GOLDEN = 0x9E3779B9
"""Odd constant (2³² / golden ratio) that spreads stream numbers across the hash input."""

# Perlin 2002's gradient set: the 12 cube edge midpoints, then (1,1,0), (−1,1,0),
# (0,−1,1), (0,−1,−1) again so that ``hash & 15`` picks one without a modulo.
PERLIN_GRADIENTS = np.array(
    [[1, 1, 0], [-1, 1, 0], [1, -1, 0], [-1, -1, 0],
     [1, 0, 1], [-1, 0, 1], [1, 0, -1], [-1, 0, -1],
     [0, 1, 1], [0, -1, 1], [0, 1, -1], [0, -1, -1],
     [1, 1, 0], [-1, 1, 0], [0, -1, 1], [0, -1, -1]],
    dtype=np.float64,
)

GRADIENT_NOISE_BOUND = float(np.sqrt(6.0))
"""Proven bound |n| ≤ max|g|·max|d| = √2·√3 (the gradients have length √2 and the offset
to a corner of the unit cell is at most √3; the fade weights sum to 1)."""

WORLEY_F1_BOUND = float(np.sqrt(3.0))
"""F1 ≤ distance to the point of the cell containing p ≤ the cell diagonal, √3."""

INV_2_32 = 1.0 / 4294967296.0


def _lowbias32(x: np.ndarray) -> np.ndarray:
    """Wellons' lowbias32 on uint32 arrays (wrapping arithmetic, done in uint64 and masked
    so NumPy never warns about overflow)."""
    x = x.astype(np.uint64)
    x ^= x >> np.uint64(16)
    x = (x * np.uint64(0x7FEB352D)) & MASK32
    x ^= x >> np.uint64(15)
    x = (x * np.uint64(0x846CA68B)) & MASK32
    x ^= x >> np.uint64(16)
    return x


def stream_key(seed: int, stream: int) -> int:
    """The 32-bit key of one noise stream (one octave of one noise) for a seed."""
    mixed = (int(seed) ^ ((int(stream) * STREAM_GOLDEN) & 0xFFFFFFFF)) & 0xFFFFFFFF
    return int(_lowbias32(np.array([mixed], dtype=np.uint64))[0])


def hash_lattice(key: int, ix: np.ndarray, iy: np.ndarray, iz: np.ndarray) -> np.ndarray:
    """uint32-valued (held in uint64) hash of integer lattice coordinates for one stream.
    Coordinates are taken modulo 2³² (two's complement), as the C code's casts do."""
    def u32(a):
        return np.asarray(a, dtype=np.int64).astype(np.uint64) & MASK32
    h = _lowbias32(u32(iz) ^ np.uint64(key))
    h = _lowbias32(u32(iy) ^ h)
    return _lowbias32(u32(ix) ^ h)


def fade(t: np.ndarray) -> np.ndarray:
    """Perlin 2002 quintic fade 6t⁵ − 15t⁴ + 10t³ (C² at the lattice)."""
    return t * t * t * (t * (t * 6.0 - 15.0) + 10.0)


def _cell(points: np.ndarray):
    points = np.asarray(points, dtype=np.float64)
    floor = np.floor(points)
    return floor.astype(np.int64), points - floor


def value_noise(points: np.ndarray, key: int) -> np.ndarray:
    """Value noise in [−1, 1] at dimensionless points (..., 3) for one stream key."""
    cell, frac = _cell(points)
    u = fade(frac)
    result = np.zeros(frac.shape[:-1])
    for corner in range(8):
        dx, dy, dz = corner & 1, (corner >> 1) & 1, (corner >> 2) & 1
        h = hash_lattice(key, cell[..., 0] + dx, cell[..., 1] + dy, cell[..., 2] + dz)
        value = h.astype(np.float64) * (2.0 * INV_2_32) - 1.0
        weight = ((u[..., 0] if dx else 1.0 - u[..., 0])
                  * (u[..., 1] if dy else 1.0 - u[..., 1])
                  * (u[..., 2] if dz else 1.0 - u[..., 2]))
        result += weight * value
    return result


def gradient_noise(points: np.ndarray, key: int) -> np.ndarray:
    """Perlin 2002 gradient noise at dimensionless points (..., 3) for one stream key."""
    cell, frac = _cell(points)
    u = fade(frac)
    result = np.zeros(frac.shape[:-1])
    for corner in range(8):
        dx, dy, dz = corner & 1, (corner >> 1) & 1, (corner >> 2) & 1
        h = hash_lattice(key, cell[..., 0] + dx, cell[..., 1] + dy, cell[..., 2] + dz)
        g = PERLIN_GRADIENTS[(h & np.uint64(15)).astype(np.intp)]
        dot = (g[..., 0] * (frac[..., 0] - dx) + g[..., 1] * (frac[..., 1] - dy)
               + g[..., 2] * (frac[..., 2] - dz))
        weight = ((u[..., 0] if dx else 1.0 - u[..., 0])
                  * (u[..., 1] if dy else 1.0 - u[..., 1])
                  * (u[..., 2] if dz else 1.0 - u[..., 2]))
        result += weight * dot
    return result


def worley_feature_point(key: int, ix, iy, iz) -> np.ndarray:
    """Feature point of lattice cell (ix, iy, iz): cell corner + uniform jitter in [0, 1)³,
    each coordinate from its own re-hash of the cell hash."""
    h = hash_lattice(key, ix, iy, iz)
    jx = _lowbias32(h ^ np.uint64(0x68E31DA4)).astype(np.float64) * INV_2_32
    jy = _lowbias32(h ^ np.uint64(0xB5297A4D)).astype(np.float64) * INV_2_32
    jz = _lowbias32(h ^ np.uint64(0x1B56C4E9)).astype(np.float64) * INV_2_32
    return np.stack([np.asarray(ix) + jx, np.asarray(iy) + jy, np.asarray(iz) + jz], axis=-1)


def worley_f1(points: np.ndarray, key: int) -> np.ndarray:
    """Worley F1: distance from dimensionless points (..., 3) to the nearest feature point
    among the 27 cells around the point's cell."""
    cell, frac = _cell(points)
    best = np.full(frac.shape[:-1], np.inf)
    for dz in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                feature = worley_feature_point(key, cell[..., 0] + dx, cell[..., 1] + dy,
                                               cell[..., 2] + dz)
                # Offset relative to the point's cell corner keeps the numbers small.
                offset = feature - cell - frac
                best = np.minimum(best, np.einsum("...i,...i->...", offset, offset))
    return np.sqrt(best)


def octave_streams(seed: int, base_stream: int, octaves: int):
    """The stream keys of ``octaves`` octaves of one noise (independent per octave)."""
    return [stream_key(seed, base_stream + k) for k in range(octaves)]


def fbm_gradient(points: np.ndarray, seed: int, octaves: int, lacunarity: float, gain: float,
                 base_stream: int = 100) -> np.ndarray:
    """fBm of gradient noise, Σₖ gainᵏ n_k(lacunarityᵏ p), NOT normalised (Musgrave)."""
    points = np.asarray(points, dtype=np.float64)
    total = np.zeros(points.shape[:-1])
    frequency, amplitude = 1.0, 1.0
    for key in octave_streams(seed, base_stream, octaves):
        total += amplitude * gradient_noise(points * frequency, key)
        frequency *= lacunarity
        amplitude *= gain
    return total


def fbm_billows(points: np.ndarray, seed: int, octaves: int, lacunarity: float, gain: float,
                base_stream: int = 200) -> np.ndarray:
    """Worley "billows" in [0, 1]: the amplitude-weighted mean over octaves of
    max(0, 1 − F1); 1 at feature points (puff centres), falling to 0 between puffs."""
    points = np.asarray(points, dtype=np.float64)
    total = np.zeros(points.shape[:-1])
    frequency, amplitude, weight_sum = 1.0, 1.0, 0.0
    for key in octave_streams(seed, base_stream, octaves):
        total += amplitude * np.maximum(0.0, 1.0 - worley_f1(points * frequency, key))
        weight_sum += amplitude
        frequency *= lacunarity
        amplitude *= gain
    return total / weight_sum if weight_sum > 0 else total


def billows_and_domes(points: np.ndarray, seed: int, octaves: int, lacunarity: float, gain: float,
                      base_stream: int = 200):
    """(billows, domes), both in [0, 1]: the amplitude-weighted means over octaves of
    max(0, 1 − F1) (:func:`fbm_billows`) and of sqrt(max(0, 1 − F1²)) (module docstring),
    from the same F1 of each octave."""
    points = np.asarray(points, dtype=np.float64)
    billows = np.zeros(points.shape[:-1])
    domes = np.zeros(points.shape[:-1])
    frequency, amplitude, weight_sum = 1.0, 1.0, 0.0
    for key in octave_streams(seed, base_stream, octaves):
        f1 = worley_f1(points * frequency, key)
        billows += amplitude * np.maximum(0.0, 1.0 - f1)
        domes += amplitude * np.sqrt(np.maximum(0.0, 1.0 - f1 * f1))
        weight_sum += amplitude
        frequency *= lacunarity
        amplitude *= gain
    if weight_sum > 0:
        return billows / weight_sum, domes / weight_sum
    return billows, domes
