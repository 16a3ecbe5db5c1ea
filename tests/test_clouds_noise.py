"""Noise and warp of the cloud kernel: analytic properties and statistics.

Bounds are proven in kernels/clouds/noise.py and warp.py; the statistical tests use
sample sizes whose standard errors are far below the tolerances.
"""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kernels.clouds import CloudDescription, MetaElement, NoiseSettings, bake_cloud, noise, warp
from kernels.clouds import vdb_io

RNG = np.random.default_rng(20261213)
SAMPLES = RNG.uniform(-50.0, 50.0, size=(60000, 3))


def test_gradient_noise_vanishes_on_the_lattice():
    lattice = RNG.integers(-1000, 1000, size=(5000, 3)).astype(np.float64)
    assert np.all(noise.gradient_noise(lattice, noise.stream_key(0, 1)) == 0.0)


def test_value_noise_interpolates_its_lattice_values():
    key = noise.stream_key(3, 7)
    lattice = RNG.integers(-1000, 1000, size=(2000, 3))
    h = noise.hash_lattice(key, lattice[:, 0], lattice[:, 1], lattice[:, 2])
    expected = h.astype(np.float64) * (2.0 / 2 ** 32) - 1.0
    np.testing.assert_allclose(noise.value_noise(lattice.astype(float), key), expected, atol=1e-15)


def test_gradient_noise_statistics():
    values = noise.gradient_noise(SAMPLES, noise.stream_key(1, 2))
    assert np.all(np.abs(values) <= noise.GRADIENT_NOISE_BOUND)
    # Symmetric gradient set (the 16 vectors sum to zero): zero mean.  The samples span
    # ~10⁶ lattice cells, so the standard error of the mean is ~std/√N.
    std = values.std()
    assert abs(values.mean()) < 5 * std / math.sqrt(values.size)
    # Perlin noise is practically within [−1, 1] and not degenerate.
    assert 0.15 < std < 0.35 and np.abs(values).max() < 1.05


def test_value_noise_statistics():
    values = noise.value_noise(SAMPLES, noise.stream_key(1, 3))
    assert np.all(np.abs(values) <= 1.0)
    assert abs(values.mean()) < 5 * values.std() / math.sqrt(values.size)


def test_fbm_energy_splits_across_octaves_as_gain_squared():
    gain, lacunarity = 0.5, 2.0
    octaves = [noise.gradient_noise(SAMPLES * lacunarity ** k, key) * gain ** k
               for k, key in enumerate(noise.octave_streams(9, 100, 5))]
    variances = np.array([o.var() for o in octaves])
    np.testing.assert_allclose(variances[1:] / variances[:-1], gain ** 2, rtol=0.05)
    total = noise.fbm_gradient(SAMPLES, 9, 5, lacunarity, gain, base_stream=100)
    np.testing.assert_allclose(total, np.sum(octaves, axis=0), atol=1e-12)
    # Independent octaves: the variances add (cross terms vanish).
    assert total.var() == pytest.approx(variances.sum(), rel=0.03)


def test_worley_f1_is_a_bounded_lipschitz_distance():
    key = noise.stream_key(4, 200)
    f1 = noise.worley_f1(SAMPLES, key)
    assert np.all(f1 >= 0.0) and np.all(f1 <= noise.WORLEY_F1_BOUND)
    # 1-Lipschitz: moving the point by δ changes the nearest distance by at most |δ|.
    delta = RNG.normal(size=SAMPLES.shape) * 0.05
    moved = noise.worley_f1(SAMPLES + delta, key)
    assert np.all(np.abs(moved - f1) <= np.linalg.norm(delta, axis=1) + 1e-12)
    # Zero exactly at the feature points.
    cells = RNG.integers(-100, 100, size=(500, 3))
    points = noise.worley_feature_point(key, cells[:, 0], cells[:, 1], cells[:, 2])
    np.testing.assert_allclose(noise.worley_f1(points, key), 0.0, atol=1e-12)


def test_worley_f1_matches_brute_force_nearest_point():
    key = noise.stream_key(5, 200)
    cells = np.stack(np.meshgrid(*[np.arange(-4, 8)] * 3, indexing="ij"), -1).reshape(-1, 3)
    features = noise.worley_feature_point(key, cells[:, 0], cells[:, 1], cells[:, 2])
    points = RNG.uniform(0.0, 4.0, size=(400, 3))
    brute = np.sqrt(((points[:, None, :] - features[None]) ** 2).sum(-1)).min(axis=1)
    np.testing.assert_allclose(noise.worley_f1(points, key), brute, atol=1e-12)


def test_billows_are_in_the_unit_interval():
    billows = noise.fbm_billows(SAMPLES[:20000], 2, 3, 2.0, 0.5)
    assert billows.min() >= 0.0 and billows.max() <= 1.0
    assert 0.05 < billows.mean() < 0.95


@settings(max_examples=40, deadline=None)
@given(amplitude=st.floats(0.0, 1e4), wavelength=st.floats(1e-3, 1e5),
       octaves=st.integers(0, 4), gain=st.floats(0.0, 1.0), seed=st.integers(0, 2 ** 32 - 1),
       offset=st.floats(-1e6, 1e6))
def test_warp_displacement_is_bounded_by_its_amplitude(amplitude, wavelength, octaves, gain, seed, offset):
    points = SAMPLES[:500] * wavelength * 0.1 + offset
    d = warp.displacement_m(points, seed, amplitude, wavelength, octaves, 2.0, gain)
    assert np.all(np.isfinite(d))
    assert np.all(np.abs(d) <= amplitude * (1.0 + 1e-12))


def test_warp_uses_its_amplitude():
    d = warp.displacement_m(SAMPLES, 1, 10.0, 20.0, 2, 2.0, 0.5)
    assert 0.5 < np.abs(d).max() / 10.0 <= 1.0
    assert abs(d.mean()) < 0.2


def test_noise_is_deterministic_for_a_seed_and_changes_with_it():
    a = noise.fbm_gradient(SAMPLES[:5000], 7, 6, 2.0, 0.5)
    b = noise.fbm_gradient(SAMPLES[:5000], 7, 6, 2.0, 0.5)
    c = noise.fbm_gradient(SAMPLES[:5000], 8, 6, 2.0, 0.5)
    np.testing.assert_array_equal(a, b)
    # Different seeds are uncorrelated fields.
    assert abs(np.corrcoef(a, c)[0, 1]) < 0.05


def test_bake_is_deterministic_for_a_seed_and_changes_with_it(tmp_path):
    noisy = NoiseSettings(warp_amplitude_m=5.0, warp_wavelength_m=30.0, detail_wavelength_m=15.0,
                          octaves=3, worley_wavelength_m=20.0, worley_octaves=1, billow_mix=0.5,
                          erosion=0.8, density_modulation=0.4)
    description = CloudDescription([MetaElement("BALL", (0, 0, 0), 60.0)], noise=noisy)

    def dense(seed, name):
        result = bake_cloud(description, voxel_size_m=4.0, seed=seed, out_path=tmp_path / name,
                            backend="numpy")
        out = np.zeros((40, 40, 40), dtype=np.float32)
        vdb_io.read_density(result.path).copyToArray(out, ijk=(-20, -20, -20))
        return out

    first, again, other = dense(1, "a.vdb"), dense(1, "b.vdb"), dense(2, "c.vdb")
    np.testing.assert_array_equal(first, again)
    assert np.count_nonzero(first) > 1000
    occupied = (first > 0) | (other > 0)
    assert np.mean(first[occupied] != other[occupied]) > 0.9
