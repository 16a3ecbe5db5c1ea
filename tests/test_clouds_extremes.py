"""Cloud kernel at its extremes: zero and huge σt, tiny and huge radii, voxel sizes at
the memory guard, many overlapping and negative elements.  Every case ends in a finite,
non-negative grid bounded by σt_max, or in a clear error; never in NaN or a partial file.
"""
import dataclasses
import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kernels.clouds import (BakeTooLarge, CloudDescription, CloudMedium, HeightProfile, MetaElement,
                            NoiseSettings, bake_cloud, sigma_t_per_m)
from kernels.clouds import bricks, evaluate, vdb_io

NOISY = NoiseSettings(warp_amplitude_m=5.0, warp_wavelength_m=30.0, detail_wavelength_m=12.0,
                      octaves=6, worley_wavelength_m=15.0, worley_octaves=2, billow_mix=0.5,
                      erosion=1.0, density_modulation=0.5)


def stored_values(path):
    grid = vdb_io.read_density(path)
    if grid.activeVoxelCount() == 0:
        return np.zeros(0, dtype=np.float32)
    lo, hi = grid.evalActiveVoxelBoundingBox()
    out = np.zeros(tuple(np.array(hi) - np.array(lo) + 1), dtype=np.float32)
    grid.copyToArray(out, ijk=lo)
    return out


def assert_physical(values, sigma_max):
    assert np.all(np.isfinite(values))
    assert np.all(values >= 0.0)
    assert np.all(values <= np.float32(sigma_max) * (1 + 1e-6))


def test_zero_extinction_gives_an_empty_grid(tmp_path):
    description = CloudDescription([MetaElement("BALL", (0, 0, 0), 50.0)], noise=NOISY,
                                   medium=CloudMedium(sigma_t_max_per_m=0.0))
    result = bake_cloud(description, voxel_size_m=4.0, out_path=tmp_path / "zero.vdb")
    assert result.active_voxel_count == 0
    assert result.bounds_min_m is None and result.bounds_max_m is None
    assert os.path.isfile(result.path)
    again = bake_cloud(description, voxel_size_m=4.0, out_path=tmp_path / "zero.vdb")
    assert again.reused_cache and again.bounds_min_m is None


@pytest.mark.parametrize("backend", ["numpy", "c"])
def test_huge_extinction_stays_finite(tmp_path, backend):
    description = CloudDescription([MetaElement("BALL", (0, 0, 0), 50.0)], noise=NOISY,
                                   medium=CloudMedium(sigma_t_max_per_m=1e30))
    result = bake_cloud(description, voxel_size_m=4.0, out_path=tmp_path / "huge.vdb", backend=backend)
    values = stored_values(result.path)
    assert values.max() > 1e29
    assert_physical(values, 1e30)


def test_extinction_beyond_float32_is_refused():
    with pytest.raises(ValueError, match="sigma_t_max_per_m"):
        CloudMedium(sigma_t_max_per_m=1e39)
    with pytest.raises(ValueError, match="sigma_t_max_per_m"):
        CloudMedium(sigma_t_max_per_m=-0.01)


@pytest.mark.parametrize("radius", [1e-9, 1e-3, 0.3])
def test_tiny_radii_give_finite_grids(tmp_path, radius):
    description = CloudDescription([MetaElement("BALL", (0.1, 0.2, 0.3), radius),
                                    MetaElement("ELLIPSOID", (0.0, 0.0, 0.0), radius,
                                                size_m=(1e-6, 1.0, 2.0))], noise=NOISY)
    result = bake_cloud(description, voxel_size_m=0.5, out_path=tmp_path / "tiny.vdb")
    assert_physical(stored_values(result.path), 0.05)
    points = np.random.default_rng(0).normal(scale=radius, size=(1000, 3))
    assert_physical(sigma_t_per_m(description, points, seed=1), 0.05)


def test_huge_radius_is_refused_with_the_bytes_needed(tmp_path):
    description = CloudDescription([MetaElement("BALL", (0, 0, 0), 1e6)], noise=NOISY)
    with pytest.raises(BakeTooLarge) as info:
        bake_cloud(description, voxel_size_m=8.0, out_path=tmp_path / "big.vdb")
    # The sphere's inscribed cube alone has (2·10⁶/√3/64)³ leaves of ~2 KB.
    assert info.value.bytes_needed > (2e6 / math.sqrt(3) / 64) ** 3 * 2000
    assert "bytes" in str(info.value)
    assert os.listdir(tmp_path) == []
    with pytest.raises(ValueError, match="radius_m"):
        MetaElement("BALL", (0, 0, 0), 1e10)


def test_huge_radius_at_a_coarse_voxel_bakes(tmp_path):
    description = CloudDescription([MetaElement("BALL", (0, 0, 0), 1e6)], noise=NOISY)
    result = bake_cloud(description, voxel_size_m=4e4, out_path=tmp_path / "coarse.vdb")
    assert result.active_voxel_count > 0
    assert_physical(stored_values(result.path), 0.05)


def test_indices_beyond_int32_are_refused(tmp_path):
    description = CloudDescription([MetaElement("BALL", (9e8, 0, 0), 10.0)], noise=NOISY)
    with pytest.raises(ValueError, match="voxel_size_m"):
        bake_cloud(description, voxel_size_m=0.1, out_path=tmp_path / "far.vdb")
    assert os.listdir(tmp_path) == []


def test_the_memory_guard_is_exact_at_its_limit(tmp_path):
    description = CloudDescription([MetaElement("BALL", (0, 0, 0), 80.0)], noise=NOISY)
    voxel = 2.0
    for backend, numpy_path in (("numpy", True), ("c", False)):
        needed, _ = bricks.estimate_bytes(description, voxel, NOISY.warp_amplitude_m, numpy_path)
        needed = math.ceil(needed)
        with pytest.raises(BakeTooLarge) as info:
            bake_cloud(description, voxel_size_m=voxel, out_path=tmp_path / "x.vdb",
                       memory_limit_bytes=needed - 1, backend=backend)
        assert info.value.bytes_needed == needed
        assert not (tmp_path / "x.vdb").exists()
        result = bake_cloud(description, voxel_size_m=voxel, out_path=tmp_path / f"{backend}.vdb",
                            memory_limit_bytes=needed, backend=backend)
        assert result.active_voxel_count > 0
        # The estimate is an upper bound of what was kept.
        assert result.brick_count * (bricks.LEAF_BYTES + bricks.BRICK_WORK_BYTES) <= needed


def test_voxel_size_sweep_across_the_guard(tmp_path):
    description = CloudDescription([MetaElement("BALL", (0, 0, 0), 100.0)], noise=NOISY)
    limit = 64 * 2 ** 20
    outcomes = []
    for voxel in (16.0, 4.0, 1.0, 0.25):
        try:
            result = bake_cloud(description, voxel_size_m=voxel, out_path=tmp_path / f"{voxel}.vdb",
                                memory_limit_bytes=limit)
            assert_physical(stored_values(result.path), 0.05)
            outcomes.append("ok")
        except BakeTooLarge as exc:
            assert exc.bytes_needed > limit
            outcomes.append("refused")
    # Finer voxels need more memory: once refused, every finer size is refused too.
    assert outcomes[0] == "ok" and outcomes[-1] == "refused"
    assert outcomes == sorted(outcomes)  # "ok" < "refused"


def test_many_overlapping_and_negative_elements(tmp_path):
    rng = np.random.default_rng(5)
    elements = [MetaElement("BALL", rng.normal(scale=5.0, size=3), 40.0, stiffness=10.0)
                for _ in range(150)]
    elements += [MetaElement("BALL", rng.normal(scale=20.0, size=3), 15.0, stiffness=10.0, negative=True)
                 for _ in range(100)]
    # No density modulation, so the core can reach σt_max exactly.
    description = CloudDescription(elements, noise=dataclasses.replace(NOISY, density_modulation=0.0))
    result = bake_cloud(description, voxel_size_m=2.0, out_path=tmp_path / "many.vdb")
    values = stored_values(result.path)
    assert_physical(values, 0.05)
    assert result.active_voxel_count > 0
    # The summed field (up to 1500) saturates σt at σt_max, never beyond.
    assert values.max() == np.float32(0.05)


KINDS = st.sampled_from(["BALL", "ELLIPSOID", "CAPSULE", "PLANE", "CUBE"])


@st.composite
def elements_strategy(draw, scale_m):
    """One random element of any kind near the origin, sized relative to ``scale_m``."""
    kind = draw(KINDS)
    radius = scale_m * 10 ** draw(st.floats(-1.5, 0.5))
    centre = draw(st.lists(st.floats(-3.0 * scale_m, 3.0 * scale_m), min_size=3, max_size=3))
    low = 1e-3 if kind == "ELLIPSOID" else 0.0
    high = 3.0 if kind == "ELLIPSOID" else scale_m
    size = draw(st.lists(st.floats(low, high), min_size=3, max_size=3))
    quat = draw(st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
        lambda q: sum(x * x for x in q) > 1e-3))
    return MetaElement(kind, centre, radius, rotation_wxyz=quat, size_m=size,
                       stiffness=draw(st.floats(0.05, 20.0)), negative=draw(st.booleans()))


@st.composite
def clouds_strategy(draw):
    """Random clouds from millimetres to kilometres: a stiff ball of radius R at the origin
    (so most clouds hold some density) plus up to six random elements within 3R."""
    scale = 10 ** draw(st.floats(-3.0, 3.0))
    elements = draw(st.lists(elements_strategy(scale), min_size=0, max_size=6))
    elements.append(MetaElement("BALL", (0, 0, 0), scale, stiffness=10.0))
    length = lambda low, high: scale * 10 ** draw(st.floats(low, high))  # noqa: E731
    noise = NoiseSettings(
        warp_amplitude_m=draw(st.sampled_from([0.0, 1.0])) * length(-3, 0),
        warp_wavelength_m=length(-2, 1), warp_octaves=draw(st.integers(0, 3)),
        detail_wavelength_m=length(-2, 1), octaves=draw(st.integers(0, 8)),
        lacunarity=draw(st.floats(1.0, 4.0)), gain=draw(st.floats(0.0, 1.0)),
        worley_wavelength_m=length(-2, 1), worley_octaves=draw(st.integers(1, 3)),
        billow_mix=draw(st.floats(0.0, 1.0)), erosion=draw(st.floats(0.0, 2.0)),
        density_modulation=draw(st.floats(0.0, 1.0)),
        billow_depth_m=draw(st.sampled_from([0.0, 1.0])) * length(-3, 0.5))
    medium = CloudMedium(sigma_t_max_per_m=draw(st.sampled_from([0.0, 1e-12, 0.05, 1.0, 1e30])))
    # Height profile: off, or a base anywhere across the central ball with a ramp from
    # nothing to several radii and an optional top.
    shape = HeightProfile()
    if draw(st.booleans()):
        base = scale * draw(st.floats(-1.5, 1.0))
        top = base + scale * 10 ** draw(st.floats(-3.0, 1.0)) if draw(st.booleans()) else None
        shape = HeightProfile(base_altitude_m=base, base_ramp_m=draw(st.sampled_from([0.0, 1.0])) * length(-3, 0.5),
                              top_altitude_m=top, base_erosion_fraction=draw(st.floats(0.0, 1.0)))
    return CloudDescription(elements, noise=noise, medium=medium,
                            threshold=draw(st.floats(0.01, 5.0)),
                            edge_softness=draw(st.floats(1e-6, 10.0)), profile=shape)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(description=clouds_strategy(), seed=st.integers(0, 2 ** 32 - 1))
def test_density_is_finite_non_negative_and_bounded_everywhere(description, seed):
    scale = description.elements[-1].radius_m
    points = np.random.default_rng(seed % 1000).normal(scale=2.0 * scale, size=(2000, 3))
    sigma = sigma_t_per_m(description, points, seed=seed)
    assert_physical(sigma, description.medium.sigma_t_max_per_m)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(description=clouds_strategy(), seed=st.integers(0, 2 ** 32 - 1),
       voxel_exponent=st.floats(-1.3, 0.0))
def test_c_matches_numpy_and_stays_physical_on_random_clouds(description, seed, voxel_exponent):
    # Voxels from a twentieth of the central ball's radius up to the radius itself.
    voxel = description.elements[-1].radius_m * 10 ** voxel_exponent
    margin = description.noise.warp_amplitude_m if description.noise.warp_octaves else 0.0
    try:
        layout = bricks.plan_bricks(description, voxel, margin, 48 * 2 ** 20)
    except BakeTooLarge as exc:
        assert exc.bytes_needed > 48 * 2 ** 20
        return
    # The 40 bricks nearest the origin (where the stiff ball is).
    nearest = np.argsort(np.abs(layout.bricks * 8 + 3.5).max(axis=1), kind="stable")[:40]
    near = bricks.sub_layout(layout, nearest)
    reference = evaluate.evaluate_chunk_numpy(description, near, 0, near.brick_count, voxel, seed)
    native = evaluate.evaluate_chunk_c(description, near, 0, near.brick_count, voxel, seed)
    assert_physical(native, description.medium.sigma_t_max_per_m)
    # A value a few ulps from the prune tolerance (1e-5·σt_max) may be kept by one path
    # and zeroed by the other, hence the absolute tolerance of twice that.
    np.testing.assert_allclose(native, reference, rtol=1e-5,
                               atol=2e-5 * description.medium.sigma_t_max_per_m)
