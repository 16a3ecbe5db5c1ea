"""The error model's metrics (kernels.quality_model): exact values fixed by their definitions."""
import math
import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from kernels import colour_space, quality_model, sky
from kernels.openvdb_module import get_openvdb

# Single scattering: these tests check the single-scattering march (see conftest.single_scattering).
pytestmark = pytest.mark.usefixtures("single_scattering")


# ----- display image and sky metrics ----------------------------------------------------
def test_tone_map_is_reinhard():
    # Reinhard et al. 2002 eq. 3: x/(1+x); exposure·L = 1 maps to ½, 3 to ¾.
    assert quality_model.tone_map(np.array([0.5, 1.5, 0.0]), 2.0) == pytest.approx([0.5, 0.75, 0.0])
    assert quality_model.tone_map(np.array([-1.0]), 1.0)[0] == 0.0   # negative light is black


@settings(max_examples=200, deadline=None)
@given(hnp.arrays(np.float64, 8, elements=st.floats(0, 1e12)), st.floats(1e-6, 1e6))
def test_tone_map_is_monotone_bounded_and_finite(values, exposure):
    mapped = quality_model.tone_map(np.sort(values), exposure)
    assert np.all(np.isfinite(mapped)) and np.all(mapped >= 0) and np.all(mapped <= 1)
    assert np.all(np.diff(mapped) >= 0)


def test_display_lab_of_grey_is_neutral_with_the_cie_lightness():
    # Equal-energy RGB in Rec.709 is D65 white; tone-mapped to ½ its Y is ½, so
    # L* = 116·(½)^{1/3} − 16 (CIE 1976), a* = b* = 0.
    lab = quality_model.display_lab(np.array([[1.0, 1.0, 1.0]]), 1.0)[0]
    assert lab[0] == pytest.approx(116 * 0.5 ** (1 / 3) - 16, abs=1e-6)
    assert abs(lab[1]) < 1e-6 and abs(lab[2]) < 1e-6


def test_display_exposure_puts_the_mean_at_middle_grey():
    rgb = np.array([[1.0, 2.0, 3.0], [0.1, 0.2, 0.05]])
    exposure = quality_model.display_exposure(rgb)
    mean = float(np.mean(rgb @ colour_space.luminance_weights()))
    assert exposure * mean == pytest.approx(0.18, rel=1e-12)
    with pytest.raises(ValueError, match="reference_rgb"):
        quality_model.display_exposure(np.zeros((3, 3)))


def test_relative_error_counts_dark_directions_against_one_percent_of_the_mean():
    weights = colour_space.luminance_weights()
    grey = np.ones(3)
    reference = np.array([grey * 1.0, grey * 1.0, grey * 0.0, grey * 2.0])   # Y = 1, 1, 0, 2; mean 1
    got = np.array([grey * 1.1, grey * 0.9, grey * 0.001, grey * 2.0])
    relative = quality_model.relative_luminance_error(got, reference)
    assert float(weights.sum()) == pytest.approx(1.0, abs=1e-9)
    assert relative == pytest.approx([0.1, 0.1, 0.001 / 0.01, 0.0], rel=1e-6)


def test_sky_errors_are_zero_against_itself_and_grow_with_the_error():
    rng = np.random.default_rng(0)
    reference = rng.uniform(0.01, 1.0, (50, 3))
    exposure = quality_model.display_exposure(reference)
    same = quality_model.sky_errors(reference, reference, exposure)
    assert all(value == pytest.approx(0.0, abs=1e-12) for value in same.values())
    small = quality_model.sky_errors(reference * 1.01, reference, exposure)
    large = quality_model.sky_errors(reference * 1.10, reference, exposure)
    assert small["relative_max"] == pytest.approx(0.01, rel=1e-9)
    assert large["relative_max"] == pytest.approx(0.10, rel=1e-9)
    assert 0 < small["delta_e_max"] < large["delta_e_max"]


def test_reference_is_converged_in_steps():
    """Doubling the reference's view and sun steps changes it by < 1e-3 (sunset, 20 directions)."""
    model, situations = quality_model.measurement_situations()
    name, elevation, azimuth = situations[0]
    sun = sky.sun_direction(elevation, azimuth)
    rows, cols = quality_model.reference_pixels(20, sun)
    directions = quality_model.pixel_directions(rows, cols)
    reference = quality_model.reference_sky_rgb(model, sun, directions)
    wavelengths = np.linspace(360, 830, quality_model.REFERENCE_WAVELENGTH_COUNT)
    finer = sky.spectral_radiance(model, wavelengths, directions, sun, 0.0,
                                  view_steps=2 * quality_model.REFERENCE_VIEW_STEPS, sun_transmittance="direct",
                                  sun_steps=2 * quality_model.REFERENCE_SUN_STEPS, backend="numpy")
    finer_rgb = finer @ colour_space.spectral_to_rgb_matrix(wavelengths).T
    assert quality_model.relative_luminance_error(reference, finer_rgb).max() < 1e-3


# ----- error directions -----------------------------------------------------------------
def test_reference_pixels_are_a_prefix_stream_over_the_upper_hemisphere():
    sun = sky.sun_direction(3.0, 258.0)
    rows, cols = quality_model.reference_pixels(600, sun)
    few_rows, few_cols = quality_model.reference_pixels(150, sun)
    assert np.array_equal(rows[:150], few_rows) and np.array_equal(cols[:150], few_cols)
    width, height = quality_model.ERROR_IMAGE_SIZE
    assert rows.min() >= 0 and rows.max() == height // 2 - 1 and cols.min() >= 0 and cols.max() < width
    assert np.all(rows[::10] == height // 2 - 1)           # every 10th on the horizon row
    near = quality_model.pixel_directions(rows[1::10], cols[1::10])
    angles = np.degrees(np.arccos(np.clip(near @ sun, -1, 1)))
    assert np.median(angles) < 15.0                        # the aerosol peak is sampled
    with pytest.raises(ValueError, match="count"):
        quality_model.reference_pixels(0, sun)


def test_bilinear_equirect_lookup_is_exact_at_texel_centres_and_linear_between():
    height, width = 16, 32
    rows, cols = np.meshgrid(np.arange(height), np.arange(width), indexing="ij")
    image = np.stack([rows * 1.0, cols * 1.0, rows + 2.0 * cols], axis=-1)
    directions = sky.equirect_directions(width, height)
    assert np.allclose(quality_model.sample_equirect_bilinear(image, directions.reshape(-1, 3)),
                       image.reshape(-1, 3), atol=1e-9)
    # Halfway between texel centres (5, 7) and (6, 8): the mean of the linear function.
    theta = math.pi * 6.0 / height          # row 5.5
    phi = math.pi * (1.0 - 2.0 * 8.0 / width)   # column 7.5
    direction = np.array([[math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)]])
    assert quality_model.sample_equirect_bilinear(image, direction)[0] == pytest.approx([5.5, 7.5, 5.5 + 15.0])
    # The seam wraps: u = 0 lies halfway between the last and first columns.
    seam = np.array([[-1.0, -1e-12, 0.0]])   # atan2 → π: u = 0
    assert quality_model.sample_equirect_bilinear(image, seam)[0][1] == pytest.approx((0 + width - 1) / 2)


# ----- cloud metrics --------------------------------------------------------------------
def _dense(values, origin=(0, 0, 0), voxel=2.0):
    return quality_model.DenseGrid(np.asarray(values, np.float32), np.array(origin), voxel)


def test_trilinear_is_exact_at_voxel_centres_and_for_linear_fields():
    i, j, k = np.meshgrid(np.arange(6), np.arange(5), np.arange(4), indexing="ij")
    values = 0.5 + 0.1 * i - 0.05 * j + 0.02 * k
    dense = _dense(values, origin=(-2, 3, 1), voxel=2.0)
    centres = (np.stack([i, j, k], -1).reshape(-1, 3) + dense.origin_index) * 2.0
    assert np.allclose(quality_model.sample_trilinear(dense, centres), values.reshape(-1), atol=1e-6)
    rng = np.random.default_rng(3)
    inner = (rng.uniform([0, 0, 0], [5, 4, 3], (200, 3)) + dense.origin_index) * 2.0
    index = inner / 2.0 - dense.origin_index
    expected = 0.5 + 0.1 * index[:, 0] - 0.05 * index[:, 1] + 0.02 * index[:, 2]
    assert np.allclose(quality_model.sample_trilinear(dense, inner), expected, atol=1e-6)
    assert quality_model.sample_trilinear(dense, np.array([[1e4, 0, 0]]))[0] == 0.0


def test_transmittance_of_a_homogeneous_block_is_beer_lambert():
    sigma = 0.01
    dense = _dense(np.full((60, 10, 10), sigma), voxel=2.0)
    origins = np.array([[10.0, 9.0, 9.0], [10.0, 9.0, 9.0]])
    directions = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    lengths = np.array([100.0, 50.0])
    got = quality_model.ray_transmittance(dense, origins, directions, lengths, step_m=1.0)
    assert got == pytest.approx(np.exp(-sigma * lengths), rel=1e-6)


def test_dense_grid_reads_back_what_an_openvdb_grid_holds():
    vdb = get_openvdb()
    grid = vdb.FloatGrid(0.0)
    values = np.zeros((5, 6, 7), np.float32)
    values[1:4, 2:5, 3:6] = np.arange(27, dtype=np.float32).reshape(3, 3, 3) + 1
    grid.copyFromArray(values, ijk=(10, -4, 2), tolerance=0.0)
    dense = quality_model.dense_grid(grid, 3.0)
    world = (np.array([11, -2, 5]) + np.array([1, 1, 1])) * 3.0      # voxel (12, -1, 6) = values[2, 3, 4]
    assert quality_model.sample_trilinear(dense, world[None, :])[0] == pytest.approx(values[2, 3, 4])
    assert float(dense.values.sum()) == pytest.approx(float(values.sum()))


# ----- the measured table file ----------------------------------------------------------
def _row(**overrides):
    row = {"wavelengths": 16, "view_steps": 32, "table": "default", "seconds_c": 0.05, "relative_mean": 0.01,
           "relative_p99": 0.02, "relative_max": 0.03, "delta_e_mean": 0.2, "delta_e_max": 0.5}
    row.update(overrides)
    return row


def test_measured_table_round_trips_and_is_written_atomically(tmp_path):
    path = tmp_path / "table.toml"
    rows = [_row(), _row(wavelengths=32, relative_max=0.01)]
    quality_model.write_measured_sky_errors(rows, {"situations": ["a 1/2 deg"], "quick": True}, path=str(path))
    assert quality_model.load_measured_sky_errors(str(path)) == rows
    assert sorted(os.listdir(tmp_path)) == ["table.toml"]      # no temporary left behind


def test_measured_table_errors_name_the_field(tmp_path):
    path = tmp_path / "bad.toml"
    row = _row()
    del row["relative_max"]
    quality_model.write_measured_sky_errors([row], {}, path=str(path))
    with pytest.raises(ValueError, match="relative_max"):
        quality_model.load_measured_sky_errors(str(path))
    quality_model.write_measured_sky_errors([_row(table="huge")], {}, path=str(path))
    with pytest.raises(ValueError, match="table"):
        quality_model.load_measured_sky_errors(str(path))
    with pytest.raises(FileNotFoundError, match="write-model"):
        quality_model.load_measured_sky_errors(str(tmp_path / "missing.toml"))


@pytest.mark.parametrize("kwargs, field", [(dict(wavelengths=1), "wavelengths"), (dict(view_steps=0), "view_steps"),
                                           (dict(wavelengths=2.5), "wavelengths"), (dict(table="x"), "table")])
def test_sky_settings_validate_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        quality_model.SkySettings(**kwargs)
