"""Cumulus shape terms: the flat condensation base (height profile), the Worley-dome
billow carve and the analytic field gradient it uses.

Expected numbers come from the formulas of kernels/clouds/profile.py and field.py
(ramp = ((z − z_base)/Δ)^(2/3), F_e = F − η·(e·T·(1 − N) + d_b·|∇F|·(1 − W))) or from
geometry, never from a previous run.
"""
import dataclasses
import math

import numpy as np
import pytest

from kernels.clouds import (CloudDescription, HeightProfile, MetaElement, NoiseSettings, bake_cloud,
                            load_cloud_preset, sigma_t_per_m)
from kernels.clouds import bricks, evaluate, field, noise, presets, profile, vdb_io

BARE = NoiseSettings.none()
KINDS_AND_SIZES = (("BALL", (0, 0, 0)), ("ELLIPSOID", (2.0, 0.5, 1.2)), ("CAPSULE", (3.0, 0, 0)),
                   ("PLANE", (2, 1, 0)), ("CUBE", (1, 2, 0.5)))


def dense_grid(path, lo, hi):
    out = np.zeros(tuple(int(h - l + 1) for l, h in zip(lo, hi)), dtype=np.float32)
    vdb_io.read_density(path).copyToArray(out, ijk=tuple(int(v) for v in lo))
    return out


# ----------------------------------------------------------------------------- gradient


@pytest.mark.parametrize("kind, size", KINDS_AND_SIZES)
@pytest.mark.parametrize("negative", [False, True])
def test_field_gradient_is_the_derivative_of_the_field(kind, size, negative):
    rng = np.random.default_rng(len(kind) + negative)
    element = MetaElement(kind, (1.0, 2.0, 3.0), 2.0, rotation_wxyz=rng.normal(size=4),
                          size_m=size, stiffness=2.5, negative=negative)
    lo, hi = element.world_bounds_m(0.5)
    points = rng.uniform(lo, hi, size=(3000, 3))
    h = 1e-6
    numeric = np.stack([(element.field(points + h * axis) - element.field(points - h * axis)) / (2 * h)
                        for axis in np.eye(3)], axis=-1)
    analytic = element.field_gradient(points)
    assert np.count_nonzero(np.linalg.norm(analytic, axis=-1)) > 100
    np.testing.assert_allclose(analytic, numeric, atol=1e-7)


def test_gradient_vanishes_at_a_balls_centre_and_outside_its_influence():
    ball = MetaElement("BALL", (5.0, 0.0, 0.0), 10.0)
    assert np.all(ball.field_gradient(np.array([[5.0, 0.0, 0.0], [16.0, 0.0, 0.0]])) == 0.0)
    # |∇f| = 6·s·r/R²·(1 − r²/R²)² along a radius.
    r = 4.0
    expected = 6.0 * 2.0 * r / 100.0 * (1.0 - r * r / 100.0) ** 2
    assert np.linalg.norm(ball.field_gradient(np.array([5.0 + r, 0.0, 0.0]))) == pytest.approx(expected)


# ----------------------------------------------------------------------------- profile


def profiled_ball(base_m=0.0, ramp_m=20.0, radius=200.0, noise=BARE, **profile_kwargs):
    return CloudDescription([MetaElement("BALL", (0.0, 0.0, 0.0), radius)], noise=noise,
                            profile=HeightProfile(base_altitude_m=base_m, base_ramp_m=ramp_m,
                                                  **profile_kwargs))


def test_ramp_is_the_adiabatic_two_thirds_power_above_the_base():
    described = profiled_ball(base_m=-30.0, ramp_m=40.0)
    bare = dataclasses.replace(described, profile=HeightProfile())
    z = np.linspace(-60.0, 40.0, 201)
    points = np.stack([np.zeros_like(z), np.zeros_like(z), z], axis=-1)
    ratio_expected = np.clip((z + 30.0) / 40.0, 0.0, 1.0) ** (2.0 / 3.0)
    shaped, plain = sigma_t_per_m(described, points), sigma_t_per_m(bare, points)
    assert np.all(plain > 0.0)
    np.testing.assert_allclose(shaped, plain * ratio_expected, rtol=1e-12, atol=1e-18)
    # An eighth of the ramp up, σt is exactly a quarter of the bare value: (1/8)^(2/3).
    eighth = np.array([[0.0, 0.0, -30.0 + 5.0]])
    assert sigma_t_per_m(described, eighth)[0] == pytest.approx(
        0.25 * sigma_t_per_m(bare, eighth)[0], rel=1e-12)


def test_zero_ramp_is_a_step_at_the_base():
    described = profiled_ball(base_m=10.0, ramp_m=0.0)
    bare = dataclasses.replace(described, profile=HeightProfile())
    points = np.array([[0.0, 0.0, 9.999], [0.0, 0.0, 10.0], [0.0, 0.0, 10.001]])
    np.testing.assert_array_equal(sigma_t_per_m(described, points),
                                  [0.0, *sigma_t_per_m(bare, points)[1:]])


@pytest.mark.parametrize("backend", ["numpy", "c"])
def test_density_is_exactly_zero_below_the_base_with_full_noise(tmp_path, backend):
    # Warp and every noise on: the base must not move, because it is a function of the
    # true altitude, not of the warped point.
    description = load_cloud_preset("cumulus-congestus").placed(center_m=(0.0, 0.0, 1500.0),
                                                                 size_m=300.0)
    base = description.profile.base_altitude_m
    assert base == pytest.approx(1500.0)
    assert description.noise.warp_amplitude_m > 0.0 and description.noise.billow_depth_m > 0.0
    voxel = 6.0
    result = bake_cloud(description, voxel_size_m=voxel, seed=3, out_path=tmp_path / "c.vdb",
                        backend=backend)
    # The lowest active voxel centre is the first one strictly above the base (at the base
    # itself the ramp is 0).
    first_above = (math.floor(base / voxel) + 1) * voxel
    assert result.bounds_min_m[2] == pytest.approx(first_above - voxel / 2)
    points = np.random.default_rng(1).uniform((-200, -200, base - 300), (200, 200, base), (20000, 3))
    assert np.all(sigma_t_per_m(description, points, seed=3) == 0.0)
    # No brick lies wholly below the base: they are culled before evaluation.
    layout = bricks.plan_bricks(description, voxel, description.noise.warp_amplitude_m, 2 ** 31)
    assert np.all((layout.bricks[:, 2] * 8 + 7) * voxel >= base)


def cumulus_columns(description, voxel, seed, tmp_path):
    """Per column (x, y) of the bake: lowest and highest active voxel index, for columns
    where the bare field just above the ramp is well inside the cloud (F > 2T)."""
    result = bake_cloud(description, voxel_size_m=voxel, seed=seed, out_path=tmp_path / "cu.vdb")
    lo = np.floor(result.bounds_min_m / voxel).astype(int)
    hi = np.ceil(result.bounds_max_m / voxel).astype(int)
    grid = dense_grid(result.path, lo, hi)
    active = grid > 0.0
    has = active.any(axis=2)
    k = np.arange(grid.shape[2])
    lowest = np.where(has, np.argmax(active, axis=2), -1) + lo[2]
    highest = np.where(has, grid.shape[2] - 1 - np.argmax(active[:, :, ::-1], axis=2), -1) + lo[2]
    del k
    x = (np.arange(grid.shape[0]) + lo[0]) * voxel
    y = (np.arange(grid.shape[1]) + lo[1]) * voxel
    X, Y = np.meshgrid(x, y, indexing="ij")
    above_ramp = description.profile.base_altitude_m + description.profile.base_ramp_m + voxel
    probe = np.stack([X, Y, np.full_like(X, above_ramp)], axis=-1)
    inner = field.metaball_field(description.elements, probe) > 2.0 * description.threshold
    return lowest[inner & has], highest[inner & has], np.count_nonzero(inner)


@pytest.mark.parametrize("preset", ["cumulus-humilis", "cumulus-congestus"])
def test_cumulus_base_is_flat_and_its_top_is_rougher(tmp_path, preset):
    description = load_cloud_preset(preset).placed(center_m=(0.0, 0.0, 1500.0), size_m=800.0)
    voxel = 10.0
    lowest, highest, inner = cumulus_columns(description, voxel, 7, tmp_path)
    assert inner > 300 and lowest.size > 0.9 * inner  # the inner footprint is (almost) all cloud
    base_index = math.ceil(1500.0 / voxel)
    ramp_voxels = math.ceil(description.profile.base_ramp_m / voxel)
    # Flat base: at least 90 % of the inner columns start within the ramp plus 2 voxels
    # of the condensation level, and none starts below it.
    assert lowest.min() >= base_index
    assert np.mean(lowest <= base_index + ramp_voxels + 2) >= 0.9
    # The top is much rougher than the base (turrets, not a lid).
    assert np.std(highest) > 4.0 * np.std(lowest)


def test_erosion_weight_keeps_the_base_smoother_than_the_top():
    p = HeightProfile(base_altitude_m=100.0, base_ramp_m=10.0, top_altitude_m=300.0,
                      base_erosion_fraction=0.25)
    np.testing.assert_allclose(profile.erosion_weight(p, np.array([0.0, 100.0, 200.0, 300.0, 900.0])),
                               [0.25, 0.25, 0.625, 1.0, 1.0])
    np.testing.assert_array_equal(profile.base_ramp(HeightProfile(), np.array([-1e9, 0.0, 1e9])), 1.0)


def test_profile_is_placed_with_the_cloud():
    unit = load_cloud_preset("cumulus-humilis")
    placed = unit.placed(center_m=(10.0, 20.0, 1500.0), size_m=800.0, rotation_z_rad=0.4)
    assert placed.profile.base_altitude_m == pytest.approx(1500.0 + 800.0 * unit.profile.base_altitude_m)
    assert placed.profile.top_altitude_m == pytest.approx(1500.0 + 800.0 * unit.profile.top_altitude_m)
    assert placed.profile.base_ramp_m == pytest.approx(800.0 * unit.profile.base_ramp_m)
    assert placed.noise.billow_depth_m == pytest.approx(800.0 * unit.noise.billow_depth_m)
    assert placed.profile.base_erosion_fraction == unit.profile.base_erosion_fraction


@pytest.mark.parametrize("kwargs, field_name", [
    (dict(base_altitude_m=float("nan")), "base_altitude_m"),
    (dict(base_altitude_m=0.0, base_ramp_m=-1.0), "base_ramp_m"),
    (dict(base_altitude_m=0.0, top_altitude_m=0.0), "top_altitude_m"),
    (dict(top_altitude_m=10.0), "top_altitude_m"),
    (dict(base_altitude_m=0.0, base_erosion_fraction=1.5), "base_erosion_fraction"),
    (dict(base_altitude_m="high"), "base_altitude_m"),
])
def test_bad_profiles_name_the_field(kwargs, field_name):
    with pytest.raises(ValueError, match=field_name):
        HeightProfile(**kwargs)


def test_bad_billow_settings_and_profile_tables_name_the_field(tmp_path):
    with pytest.raises(ValueError, match="billow_depth_m"):
        NoiseSettings(billow_depth_m=-1.0)
    with pytest.raises(ValueError, match="worley_octaves"):
        NoiseSettings(billow_depth_m=5.0, worley_octaves=0)
    with pytest.raises(ValueError, match="profile"):
        CloudDescription([MetaElement("BALL", (0, 0, 0), 1.0)], profile={"base_altitude_m": 0.0})
    text = ('length_unit = "m"\n[profile]\nbase_altitude = 0.0\nceiling = 3.0\n'
            '[[elements]]\nkind = "BALL"\ncenter = [0, 0, 0]\nradius = 10.0\n')
    path = tmp_path / "cloud.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match="ceiling"):
        presets.load_description_file(str(path))
    path.write_text(text.replace("ceiling = 3.0", "top_altitude = -5.0"))
    with pytest.raises(ValueError, match=r"\[profile\].*top_altitude_m"):
        presets.load_description_file(str(path))


# ----------------------------------------------------------------------------- billows


def test_domes_are_unit_spheres_about_the_feature_points():
    rng = np.random.default_rng(3)
    points = rng.uniform(-20, 20, size=(20000, 3))
    billows, domes = noise.billows_and_domes(points, seed=5, octaves=1, lacunarity=2.0, gain=0.5)
    f1 = noise.worley_f1(points, noise.stream_key(5, 200))
    np.testing.assert_allclose(domes, np.sqrt(np.maximum(0.0, 1.0 - f1 ** 2)), rtol=1e-12)
    np.testing.assert_allclose(billows, np.maximum(0.0, 1.0 - f1), rtol=1e-12)
    # sqrt((1 − F1)(1 + F1)) ≥ 1 − F1: a dome is rounder (fuller) than the cone.
    assert np.all(domes >= billows - 1e-15)
    assert 0.0 <= domes.min() and domes.max() <= 1.0
    # At a feature point the dome is exactly 1.
    feature = noise.worley_feature_point(noise.stream_key(5, 200), np.array([3]), np.array([-2]),
                                         np.array([7]))
    assert noise.billows_and_domes(feature, 5, 1, 2.0, 0.5)[1][0] == pytest.approx(1.0, abs=1e-12)
    # Several octaves: still in [0, 1], with less spread than one octave (an average of
    # independent octaves).
    _, many = noise.billows_and_domes(points, seed=5, octaves=3, lacunarity=2.0, gain=0.5)
    assert 0.0 <= many.min() and many.max() <= 1.0
    assert many.std() < domes.std()


def carved_radius(description, direction, seed, radius):
    """Outermost radius with σt > 0 along a ray from the origin (0.05 m steps)."""
    r = np.arange(0.0, radius, 0.05)
    sigma = sigma_t_per_m(description, r[:, None] * direction, seed=seed)
    return r[np.flatnonzero(sigma > 0.0).max()]


@pytest.mark.parametrize("stiffness", [2.0, 10.0])
def test_billow_carve_moves_the_surface_inward_by_its_depth_in_metres(stiffness):
    # The carve d_b·|∇F|·(1 − W) is a displacement: the surface moves inward by about
    # d_b·(1 − W) metres whatever the field's steepness (a stiffness of 10 is 5× steeper).
    radius, depth = 100.0, 4.0
    settings = NoiseSettings(worley_wavelength_m=30.0, worley_octaves=2, billow_mix=0.0,
                             billow_depth_m=depth, octaves=0)
    carved = CloudDescription([MetaElement("BALL", (0, 0, 0), radius, stiffness=stiffness)],
                              noise=settings)
    bare_surface = carved.elements[0].surface_radius_m(carved.threshold)
    rng = np.random.default_rng(int(stiffness))
    errors = []
    for direction in rng.normal(size=(12, 3)):
        direction /= np.linalg.norm(direction)
        r_c = carved_radius(carved, direction, 9, radius)
        _, domes = field.detail_terms(carved, (r_c * direction)[None], 9)
        predicted = depth * (1.0 - domes[0])
        assert 0.0 <= bare_surface - r_c <= depth + 0.1
        errors.append(abs((bare_surface - r_c) - predicted))
    # First order in d_b/R plus the 5 cm ray step.
    assert max(errors) < 0.15 * depth + 0.1


def test_billows_leave_the_core_alone():
    # Where the summed field is flat (a ball's centre: ∇F = 0) the billows cannot carve.
    settings = NoiseSettings(worley_wavelength_m=30.0, worley_octaves=3, billow_mix=0.0,
                             billow_depth_m=50.0, octaves=0)
    carved = CloudDescription([MetaElement("BALL", (0, 0, 0), 100.0)], noise=settings)
    bare = dataclasses.replace(carved, noise=BARE)
    centre = np.zeros((1, 3))
    assert sigma_t_per_m(carved, centre, seed=2)[0] == sigma_t_per_m(bare, centre)[0]
    # ... and a billow carve only ever removes density.
    points = np.random.default_rng(4).uniform(-100, 100, size=(20000, 3))
    assert np.all(sigma_t_per_m(carved, points, seed=2) <= sigma_t_per_m(bare, points))


# ----------------------------------------------------------------------------- C path


def test_c_matches_numpy_with_profile_and_billow_carve():
    quat = np.array([0.8, 0.2, -0.3, 0.4])
    elements = [
        MetaElement("BALL", (0.0, 0.0, 0.0), 60.0, stiffness=2.5),
        MetaElement("ELLIPSOID", (45.0, 10.0, 5.0), 40.0, size_m=(1.5, 0.8, 0.6), rotation_wxyz=quat),
        MetaElement("CAPSULE", (-40.0, 30.0, 0.0), 25.0, size_m=(30.0, 0, 0), rotation_wxyz=quat[::-1]),
        MetaElement("PLANE", (0.0, -50.0, -10.0), 15.0, size_m=(30.0, 20.0, 0)),
        MetaElement("CUBE", (10.0, 40.0, 30.0), 15.0, size_m=(10.0, 5.0, 8.0), stiffness=1.5),
        MetaElement("BALL", (0.0, 0.0, 30.0), 30.0, negative=True),
    ]
    settings = NoiseSettings(warp_amplitude_m=6.0, warp_wavelength_m=40.0, detail_wavelength_m=18.0,
                             octaves=4, worley_wavelength_m=22.0, worley_octaves=3, billow_mix=0.3,
                             erosion=0.5, density_modulation=0.3, billow_depth_m=12.0)
    for shape in (HeightProfile(base_altitude_m=-20.0, base_ramp_m=9.0, top_altitude_m=40.0,
                                base_erosion_fraction=0.3),
                  HeightProfile(base_altitude_m=-8.0), HeightProfile()):
        description = CloudDescription(elements, noise=settings, profile=shape)
        layout = bricks.plan_bricks(description, 3.0, settings.warp_amplitude_m, 2 ** 31)
        reference = evaluate.evaluate_chunk_numpy(description, layout, 0, layout.brick_count, 3.0, 5)
        native = evaluate.evaluate_chunk_c(description, layout, 0, layout.brick_count, 3.0, 5)
        assert np.count_nonzero(reference) > 5000
        np.testing.assert_allclose(native, reference, rtol=1e-6, atol=1e-12)
        assert np.mean((native > 0) != (reference > 0)) < 1e-4


def test_sparse_bake_with_profile_equals_dense_reference(tmp_path):
    description = load_cloud_preset("cumulus-humilis").placed(center_m=(0.0, 0.0, 300.0), size_m=160.0)
    voxel = 4.0
    result = bake_cloud(description, voxel_size_m=voxel, seed=2, out_path=tmp_path / "s.vdb")
    layout = bricks.plan_bricks(description, voxel, description.noise.warp_amplitude_m, 2 ** 31)
    lo, hi = layout.domain_min_index - 8, layout.domain_max_index + 8
    stored = dense_grid(result.path, lo, hi)
    index = np.stack(np.meshgrid(*[np.arange(a, b + 1) for a, b in zip(lo, hi)], indexing="ij"), axis=-1)
    reference = sigma_t_per_m(description, index * voxel, seed=2).astype(np.float32)
    assert np.count_nonzero(reference) > 1000
    np.testing.assert_allclose(stored, reference, rtol=1e-5, atol=field.prune_tolerance_per_m(description))


def test_the_new_terms_are_deterministic_per_seed_and_change_with_it():
    description = load_cloud_preset("cumulus-humilis").placed(center_m=(0.0, 0.0, 1500.0), size_m=400.0)
    points = np.random.default_rng(6).uniform((-200, -200, 1480), (200, 200, 1700), size=(20000, 3))
    a = sigma_t_per_m(description, points, seed=3)
    b = sigma_t_per_m(description, points, seed=3)
    c = sigma_t_per_m(description, points, seed=4)
    np.testing.assert_array_equal(a, b)
    assert np.count_nonzero(a) > 2000 and np.mean(a != c) > 0.05
    # Only the seed differs, and it cannot move the base: both are 0 below it.
    below = points[:, 2] < 1500.0
    assert np.all(a[below] == 0.0) and np.all(c[below] == 0.0)
