"""Realism of baked cloud fields against observations (kernels/clouds/realism.py), per type
against the ranges kernels/clouds/cloud_types.py cites: a test fails when a type drifts out.

Every number is measured from the baked grids: the projected mask (τ ≥ 0.03 seen from
below), its components, their areas and perimeters, σt of the voxels, τ of the columns.
The voxels are coarse (30–100 m) to keep the file fast; the cumulus field is the 20 km
benchmark field of bench/cloud_field.py (which measures more seeds)."""
import math

import numpy as np
import pytest

from kernels.clouds import cloud_types, columns, field_bake, realism
from kernels.clouds.population import FieldSpec, generate_field

LOVEJOY_D = (1.30, 1.40)


def bake_and_measure(tmp_path_factory, spec, voxel_m, name):
    field = generate_field(spec)
    out = str(tmp_path_factory.mktemp(name))
    field_bake.bake_field(field, out, field_bake.plan_field_bake(field, voxel_size_m=voxel_m))
    return field, out, realism.field_realism(field, out, voxel_m)


def within(value, bounds):
    return bounds[0] <= value <= bounds[1]


# ----------------------------------------------------------------------------- cumulus


SEEDS = (1, 2, 3, 4, 5, 6)
"""The benchmark field is checked over these seeds: every claim holds for each of them."""


@pytest.fixture(scope="module")
def cumulus_fields(tmp_path_factory):
    """The benchmark field (bench/cloud_field.py): 20 km × 20 km, coverage 0.3, about 235
    clouds, baked at 40 m, once per seed and module (about 25 CPU s a seed)."""
    baked = {}

    def get(seed):
        if seed not in baked:
            spec = FieldSpec(region_size_m=(20000.0, 20000.0), types=(("cumulus", 1.0),), coverage=0.3, seed=seed)
            baked[seed] = bake_and_measure(tmp_path_factory, spec, 40.0, f"cumulus-{seed}")
        return baked[seed]
    return get


@pytest.fixture(scope="module")
def cumulus(cumulus_fields):
    return cumulus_fields(SEEDS[0])


@pytest.mark.parametrize("seed", SEEDS)
def test_cumulus_field_has_the_coverage_asked_for(cumulus_fields, seed):
    _, _, measured = cumulus_fields(seed)
    assert abs(measured["coverage"] - 0.3) <= 0.03


def test_congestus_field_has_the_coverage_asked_for(congestus):
    _, _, measured = congestus
    assert abs(measured["coverage"] - 0.25) <= 0.03


@pytest.mark.parametrize("seed", SEEDS)
def test_cumulus_field_area_perimeter_dimension_is_lovejoys(cumulus_fields, seed):
    _, _, measured = cumulus_fields(seed)
    assert measured["fractal_dimension_clouds"] > 100
    assert within(measured["fractal_dimension"], LOVEJOY_D), measured["fractal_dimension"]


@pytest.mark.parametrize("seed", SEEDS)
def test_cumulus_field_size_distribution_has_the_requested_exponent(cumulus_fields, seed):
    field, _, measured = cumulus_fields(seed)
    assert measured["size_exponent_clouds"] > 100
    assert abs(measured["size_exponent"] - 1.7) <= 0.15, measured["size_exponent"]
    # The sizes drawn follow the law far more closely than independent draws would (their
    # maximum-likelihood b scatters by its Fisher error, about 0.10 for 235 clouds): the
    # generator draws one size per equal-probability stratum.
    drawn, drawn_se, count = realism.power_law_exponent([c.size_m for c in field.clouds], 200.0, 2000.0)
    assert count == len(field.clouds) and abs(drawn - 1.7) <= 0.2 * drawn_se, (drawn, drawn_se)


def test_cumulus_clouds_do_not_overlap_seen_from_below(cumulus):
    field, out, _ = cumulus
    per_cloud = realism.cloud_columns(out, realism.read_index(out))
    lo, hi = field.spec.bounds_m
    count = np.zeros(tuple(int(round((b - a) / 40.0)) for a, b in zip(lo, hi)), dtype=np.int64)
    for c in per_cloud.values():
        tau, _, _ = columns.mosaic([c], lo, hi, 40.0)
        count += tau >= columns.MASK_OPTICAL_DEPTH
    # Exclusion discs keep the footprints apart; where two clouds' columns meet, they share
    # at most a rasterised edge.
    assert np.count_nonzero(count > 1) <= 0.002 * np.count_nonzero(count)


@pytest.fixture(scope="module")
def congestus(tmp_path_factory):
    # Sizes above 1.6 km are rare in the cumulus family's l^-1.7 between 0.2 and 2 km (the
    # benchmark field holds none), so congestus gets its own 20 km field: about 20 clouds.
    spec = FieldSpec(region_size_m=(20000.0, 20000.0), types=(("cumulus-congestus", 1.0),), coverage=0.25, seed=1)
    return bake_and_measure(tmp_path_factory, spec, 40.0, "congestus")


@pytest.mark.parametrize("species", ["cumulus-humilis", "cumulus-mediocris", "cumulus-congestus"])
def test_cumulus_species_media_and_shapes_are_in_their_sourced_ranges(request, species):
    _, _, measured = request.getfixturevalue("congestus" if species == "cumulus-congestus" else "cumulus")
    kind = cloud_types.TYPES[species]
    t = measured["types"][species]
    assert t["clouds"] >= 10
    q25, median, q75 = t["sigma_t_per_km_quartiles"]
    assert within(median, kind.extinction_range_per_km) and q75 <= kind.extinction_range_per_km[1]
    assert within(t["tau_mean"], kind.optical_depth_range)
    lo, hi = t["depth_to_width_range"]
    assert kind.depth_to_width[0] <= lo and hi <= kind.depth_to_width[1]
    # The flat condensation base: the lowest active voxel of the inner columns varies by
    # under half a voxel in the typical cloud.
    assert t["base_flatness_voxels_median"] < 0.5


# ----------------------------------------------------------------------------- decks and layers


@pytest.fixture(scope="module")
def deck(tmp_path_factory):
    spec = FieldSpec(region_size_m=(9000.0, 9000.0), types=(("stratocumulus", 1.0),), coverage=0.85, seed=2)
    return bake_and_measure(tmp_path_factory, spec, 30.0, "deck")


def test_stratocumulus_deck_is_thick_dense_and_covers_what_was_asked(deck):
    _, _, measured = deck
    kind = cloud_types.TYPES["stratocumulus"]
    assert abs(measured["coverage"] - 0.85) <= 0.03
    t = measured["types"]["stratocumulus"]
    assert kind.thickness_range_m[0] <= t["thickness_m_range"][0]
    assert t["thickness_m_range"][1] <= kind.thickness_range_m[1]
    assert within(t["tau_mean"], kind.optical_depth_range)
    q25, median, q75 = t["sigma_t_per_km_quartiles"]
    assert kind.extinction_range_per_km[0] <= q25 and q75 <= kind.extinction_range_per_km[1]
    assert t["base_flatness_voxels_median"] < 0.5


@pytest.fixture(scope="module")
def two_layers(tmp_path_factory):
    spec = FieldSpec(region_size_m=(9000.0, 9000.0), types=(("cumulus-humilis", 1.0), ("altocumulus", 1.0)),
                     coverage=0.45, seed=4, size_min_m=200.0, size_max_m=900.0,
                     base_altitudes_m=(("altocumulus", 3500.0),))
    return bake_and_measure(tmp_path_factory, spec, 30.0, "layers")


def test_independent_layers_cover_the_union_seen_from_below(two_layers):
    field, _, measured = two_layers
    per_type = field.summary["types"]
    union = 1.0 - (1.0 - per_type["cumulus-humilis"]["coverage_target"]) * \
        (1.0 - per_type["altocumulus"]["coverage_target"])
    assert union == pytest.approx(0.45, abs=1e-6)
    assert abs(measured["coverage"] - 0.45) <= 0.03


def test_altocumulus_is_a_thin_mid_level_sheet(two_layers):
    field, _, measured = two_layers
    kind = cloud_types.TYPES["altocumulus"]
    t = measured["types"]["altocumulus"]
    assert within(t["tau_mean"], kind.optical_depth_range)
    assert kind.thickness_range_m[0] <= t["thickness_m_range"][0]
    assert t["thickness_m_range"][1] <= kind.thickness_range_m[1]
    q25, median, q75 = t["sigma_t_per_km_quartiles"]
    assert kind.extinction_range_per_km[0] <= q25 and q75 <= kind.extinction_range_per_km[1]
    bases = [c.description.profile.base_altitude_m for c in field.clouds if c.type == "altocumulus"]
    assert all(within(b, kind.base_altitude_range_m) for b in bases)


# ----------------------------------------------------------------------------- cirrus


@pytest.fixture(scope="module")
def cirrus(tmp_path_factory):
    spec = FieldSpec(region_size_m=(24000.0, 24000.0), types=(("cirrus", 1.0),), coverage=0.3, seed=5,
                     shear_tilt_deg=20.0, shear_azimuth_deg=60.0)
    return bake_and_measure(tmp_path_factory, spec, 100.0, "cirrus")


def test_cirrus_is_high_thin_ice_with_its_own_phase(cirrus):
    field, _, measured = cirrus
    kind = cloud_types.TYPES["cirrus"]
    assert abs(measured["coverage"] - 0.3) <= 0.03
    t = measured["types"]["cirrus"]
    assert within(t["tau_mean"], kind.optical_depth_range)
    assert t["tau_mean_range"][1] <= kind.optical_depth_range[1]
    q25, median, q75 = t["sigma_t_per_km_quartiles"]
    assert kind.extinction_range_per_km[0] <= q25 and q75 <= kind.extinction_range_per_km[1]
    assert kind.thickness_range_m[0] <= t["thickness_m_range"][0]
    assert t["thickness_m_range"][1] <= kind.thickness_range_m[1]
    for cloud in field.clouds:
        medium = cloud.description.medium
        assert medium.phase_function == "hg" and medium.phase_g == pytest.approx(0.75)
        z = [e.center_m[2] for e in cloud.description.elements]
        assert within(min(z), kind.base_altitude_range_m) and max(z) <= kind.base_altitude_range_m[1]
    # Fibres along the wind (azimuth 60°: the direction (sin 60°, cos 60°) in x, y).
    wind = np.array([math.sin(math.radians(60.0)), math.cos(math.radians(60.0))])
    along = [abs(math.cos(c.rotation_z_rad) * wind[0] + math.sin(c.rotation_z_rad) * wind[1])
             for c in field.clouds]
    assert np.median(along) > 0.95
