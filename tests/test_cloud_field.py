"""Cloud fields (kernels/clouds/population.py): validation, determinism, sizes, spacing,
clustering, shear, and the statistics of kernels/clouds/realism.py on shapes with known
answers.  The realism of baked fields against observations is in test_cloud_types.py."""
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from kernels.clouds import __main__ as cli
from kernels.clouds import cloud_types, columns, placement, population, realism
from kernels.clouds.population import FieldSpec, generate_field


# ----------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("changes, field", [
    (dict(coverage=1.5), "coverage"),
    (dict(coverage=-0.1), "coverage"),
    (dict(region_size_m=(0.0, 1000.0)), "region_size_m"),
    (dict(region_size_m=(60000.0, 1000.0)), "region_size_m"),
    (dict(size_min_m=900.0, size_max_m=400.0), "size_min_m"),
    (dict(size_min_m=-5.0), "size_min_m"),
    (dict(types=(("nimbus", 1.0),)), "types"),
    (dict(types=(("cumulus", 0.0),)), "types.cumulus"),
    (dict(types=(("cumulus", 1.0), ("cumulus-humilis", 1.0))), "types"),
    (dict(spacing=0.1), "spacing"),
    (dict(shear_tilt_deg=75.0), "shear_tilt_deg"),
    (dict(seed=-1), "seed"),
    (dict(clustering=float("nan")), "clustering"),
    (dict(base_altitudes_m=(("cumulus", 20000.0),)), "base_altitudes_m.cumulus"),
])
def test_bad_input_is_one_error_naming_the_field(changes, field):
    arguments = dict(region_size_m=(4000.0, 4000.0))
    arguments.update(changes)
    with pytest.raises(ValueError) as error:
        FieldSpec(**arguments)
    assert str(error.value).startswith(f"{field}: ")


@pytest.mark.parametrize("argv, field", [
    (["--coverage", "1.5"], "coverage"),
    (["--region", "0x5000"], "region_size_m"),
    (["--region", "60000x5000"], "region_size_m"),
    (["--size-min", "900", "--size-max", "400"], "size_min_m"),
    (["--region", "5000"], "--region"),
    (["--type", "cumulus:heavy"], "--type"),
])
def test_cli_bad_input_exits_2_with_one_line(tmp_path, capsys, argv, field):
    out = tmp_path / "f.json"
    assert cli.main(["field", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"python -m kernels.clouds: error: {field}: ")
    assert not out.exists()


# ----------------------------------------------------------------------------- determinism


SMALL = dict(region_size_m=(5000.0, 4000.0), coverage=0.2, size_min_m=200.0, size_max_m=700.0)


def test_same_seed_same_field_other_seed_other_field(tmp_path):
    a = generate_field(FieldSpec(seed=5, **SMALL))
    b = generate_field(FieldSpec(seed=5, **SMALL))
    c = generate_field(FieldSpec(seed=6, **SMALL))
    assert json.dumps(a.to_dict()) == json.dumps(b.to_dict())
    assert json.dumps(a.to_dict()) != json.dumps(c.to_dict())
    path = tmp_path / "field.json"
    population.write_field(a, str(path))
    again = population.read_field(str(path))
    assert again.to_dict() == a.to_dict()
    assert again.clouds[0].description == a.clouds[0].description


def test_a_field_file_with_a_bad_cloud_names_it(tmp_path):
    data = generate_field(FieldSpec(seed=1, **SMALL)).to_dict()
    data["clouds"][1]["description"]["medium"]["albedo"] = 2.0
    with pytest.raises(ValueError, match=r"clouds\[1\]\.description"):
        population.CloudField.from_dict(data)


def test_zero_coverage_is_an_empty_field():
    field = generate_field(FieldSpec(region_size_m=(3000.0, 3000.0), coverage=0.0))
    assert field.clouds == () and field.summary["coverage_expected"] == 0.0


# ----------------------------------------------------------------------------- sizes


@settings(max_examples=25, deadline=None)
@given(exponent=st.floats(1.1, 2.6), size_min=st.floats(50.0, 500.0), ratio=st.floats(4.0, 40.0))
def test_power_law_sampler_and_estimator_agree(exponent, size_min, ratio):
    rng = np.random.default_rng(int(exponent * 1000 + size_min))
    sizes = placement.power_law_sizes(rng, 20000, size_min, size_min * ratio, exponent)
    assert sizes.min() >= size_min and sizes.max() <= size_min * ratio
    b, se, n = realism.power_law_exponent(sizes, size_min, size_min * ratio)
    assert n == 20000
    assert abs(b - exponent) < 4.0 * se + 1e-3


def test_power_law_sampler_matches_the_distribution_function():
    # P(l ≤ x) = (x^(1−b) − lo^(1−b)) / (hi^(1−b) − lo^(1−b)), checked at the quartiles.
    rng = np.random.default_rng(2)
    lo, hi, b = 100.0, 3000.0, 1.7
    sizes = placement.power_law_sizes(rng, 200000, lo, hi, b)
    for x in (150.0, 300.0, 1000.0):
        expected = (x ** (1 - b) - lo ** (1 - b)) / (hi ** (1 - b) - lo ** (1 - b))
        assert abs(np.mean(sizes <= x) - expected) < 0.005


@settings(max_examples=20, deadline=None)
@given(exponent=st.floats(1.1, 2.6), count=st.integers(1, 400), seed=st.integers(0, 2 ** 31))
def test_stratified_sizes_put_one_draw_in_each_equal_probability_stratum(exponent, count, seed):
    # Exactly k of the N sizes lie below the law's k/N quantile, for every k: the sample's
    # distribution function is within 1/N of the law's everywhere.
    lo, hi = 200.0, 2000.0
    sizes = placement.power_law_sizes(np.random.default_rng(seed), count, lo, hi, exponent, stratified=True)
    k = np.arange(count + 1)
    quantiles = (lo ** (1 - exponent) + k / count * (hi ** (1 - exponent) - lo ** (1 - exponent))) ** (1 / (1 - exponent))
    below = np.searchsorted(np.sort(sizes), quantiles)
    assert np.array_equal(below[1:-1], k[1:-1])


def test_stratified_sizes_recover_the_exponent_far_inside_the_fisher_error():
    # Independent draws' maximum-likelihood b scatters by its Fisher error; stratified ones
    # (one per equal-probability stratum) track the law: over 30 samples of 235 sizes
    # (the benchmark field's count) the scatter is under a fifth of it, and independent
    # draws' is not.
    def scatter(stratified):
        estimates = []
        for seed in range(30):
            rng = np.random.default_rng(seed)
            sizes = placement.power_law_sizes(rng, 235, 200.0, 2000.0, 1.7, stratified=stratified)
            b, se, _ = realism.power_law_exponent(sizes, 200.0, 2000.0)
            estimates.append(b)
        return float(np.std(estimates)), se
    spread, se = scatter(True)
    assert spread < 0.2 * se
    spread, se = scatter(False)
    assert spread > 0.5 * se


def test_power_law_mean_area_is_the_second_moment():
    rng = np.random.default_rng(4)
    for b in (1.0, 1.7, 3.0):
        sizes = placement.power_law_sizes(rng, 400000, 150.0, 2500.0, b)
        assert placement.power_law_mean_area_m2(150.0, 2500.0, b) == pytest.approx(np.mean(sizes ** 2), rel=0.01)


def test_coverage_of_independent_layers_multiplies_the_clear_sky():
    spec = FieldSpec(region_size_m=(5000.0, 5000.0), coverage=0.5,
                     types=(("cumulus", 2.0), ("altocumulus", 1.0), ("cirrus", 1.0)))
    split = population._split_coverage(spec)
    assert split["cumulus"] == pytest.approx(2.0 * split["altocumulus"])
    clear = (1 - split["cumulus"]) * (1 - split["altocumulus"]) * (1 - split["cirrus"])
    assert 1.0 - clear == pytest.approx(0.5, abs=1e-9)


# ----------------------------------------------------------------------------- mask statistics


def test_squares_have_exact_areas_perimeters_and_dimension_one():
    mask = np.zeros((200, 200), dtype=bool)
    sides = (2, 3, 5, 8, 13, 21, 34)
    x = 2
    for side in sides:
        mask[x:x + side, 5:5 + side] = True
        x += side + 2
    stats = realism.mask_statistics(mask, 10.0)
    assert stats.clouds == len(sides)
    order = np.argsort(stats.areas_m2)
    np.testing.assert_allclose(stats.areas_m2[order], [100.0 * s * s for s in sides])
    np.testing.assert_allclose(stats.perimeters_m[order], [40.0 * s for s in sides])
    d, se, n = realism.area_perimeter_dimension(stats, min_cells=1)
    assert n == len(sides) and d == pytest.approx(1.0, abs=1e-9)
    assert stats.coverage == pytest.approx(sum(s * s for s in sides) / 200.0 ** 2)


def test_columns_of_a_ball_are_its_chords():
    # A bare ball (σt saturating at σt_max inside its surface): τ at the centre column is
    # about σt_max times the chord, and the mask's area is about π r² of the visible surface.
    from kernels.clouds import CloudDescription, MetaElement, NoiseSettings, CloudMedium
    ball = CloudDescription([MetaElement("BALL", (0.0, 0.0, 1000.0), 200.0, stiffness=10.0)],
                            noise=NoiseSettings.none(), medium=CloudMedium(sigma_t_max_per_m=0.05),
                            edge_softness=0.01)
    c = columns.from_description(ball, 4.0, seed=0)
    surface = ball.elements[0].surface_radius_m(ball.threshold)
    assert c.projected_area_m2() == pytest.approx(math.pi * surface ** 2, rel=0.03)
    assert c.tau.max() == pytest.approx(0.05 * 2 * surface, rel=0.03)


# ----------------------------------------------------------------------------- placement


@pytest.fixture(scope="module")
def small_field():
    return generate_field(FieldSpec(region_size_m=(8000.0, 6000.0), coverage=0.2, seed=2,
                                    size_min_m=200.0, size_max_m=1200.0))


def test_clouds_lie_in_the_region_and_share_a_flat_condensation_level(small_field):
    (x0, y0), (x1, y1) = small_field.spec.bounds_m
    bases = []
    for cloud in small_field.clouds:
        x, y, base = cloud.base_center_m
        assert x0 <= x <= x1 and y0 <= y <= y1
        assert cloud.description.profile.base_altitude_m == pytest.approx(base)
        bases.append(base)
    assert np.ptp(bases) <= 2 * placement.BASE_JITTER_M
    assert abs(np.mean(bases) - cloud_types.TYPES["cumulus-humilis"].base_altitude_m) < placement.BASE_JITTER_M


def test_a_sheared_field_tilts_every_element_by_the_shear(small_field):
    sheared = generate_field(FieldSpec(region_size_m=(8000.0, 6000.0), coverage=0.2, seed=2, size_min_m=200.0,
                                       size_max_m=1200.0, shear_tilt_deg=30.0, shear_azimuth_deg=90.0))

    def slopes(field):
        """Regression of the elements' x and y on their height, pooled over the clouds
        (each cloud's own means removed)."""
        sxz = syz = szz = 0.0
        for cloud in field.clouds:
            p = np.array([e.center_m for e in cloud.description.elements if not e.negative])
            p -= p.mean(axis=0)
            sxz, syz, szz = sxz + p[:, 0] @ p[:, 2], syz + p[:, 1] @ p[:, 2], szz + p[:, 2] @ p[:, 2]
        return sxz / szz, syz / szz

    # The same clouds (same seed), every element moved east by tan(30°)·(z − base): the
    # pooled slope along x grows by exactly the shear, along y it stays.
    assert [len(c.description.elements) for c in sheared.clouds] == \
        [len(c.description.elements) for c in small_field.clouds]
    (x0, y0), (x1, y1) = slopes(small_field), slopes(sheared)
    assert x1 - x0 == pytest.approx(math.tan(math.radians(30.0)), abs=0.05)
    assert y1 - y0 == pytest.approx(0.0, abs=0.05)


def test_clustering_raises_the_dispersion_of_counts():
    def dispersion(clustering):
        field = generate_field(FieldSpec(region_size_m=(12000.0, 12000.0), coverage=0.06, seed=4,
                                         size_min_m=150.0, size_max_m=300.0, clustering=clustering,
                                         cluster_radius_m=800.0))
        xy = np.array([c.base_center_m[:2] for c in field.clouds])
        counts, _, _ = np.histogram2d(xy[:, 0], xy[:, 1], bins=6, range=[[-6000, 6000], [-6000, 6000]])
        return counts.var() / counts.mean(), len(field.clouds)
    uniform, n_uniform = dispersion(0.0)
    clustered, n_clustered = dispersion(0.9)
    assert n_uniform > 60 and n_clustered > 60
    assert uniform < 2.0            # about 1 for a Poisson-like pattern (less with exclusion)
    assert clustered > 2.0 * uniform


def test_a_cloud_too_wide_for_the_region_is_refused():
    with pytest.raises(ValueError, match="^size_max_m: "):
        generate_field(FieldSpec(region_size_m=(2000.0, 2000.0), coverage=0.6, size_min_m=1900.0,
                                 size_max_m=2000.0))


def test_an_unreachable_coverage_is_refused_with_what_was_reached():
    with pytest.raises(ValueError, match=r"^coverage: 0\.9 cannot be reached without overlaps"):
        generate_field(FieldSpec(region_size_m=(4000.0, 4000.0), coverage=0.9, size_min_m=300.0,
                                 size_max_m=600.0))


def test_a_field_of_too_many_clouds_is_refused_before_they_are_drawn():
    # 0.9 of 50 km × 50 km in clouds of 50-60 m is about 7e5 clouds: refused up front, naming
    # the coverage and the limit, before any size is drawn.
    spec = FieldSpec(region_size_m=(50000.0, 50000.0), types=(("cumulus", 1.0),), coverage=0.9,
                     size_min_m=50.0, size_max_m=60.0, seed=1)
    with pytest.raises(ValueError, match=f"coverage: 0.9 of this region needs more than {placement.MAX_CLOUDS} clouds"):
        generate_field(spec)
