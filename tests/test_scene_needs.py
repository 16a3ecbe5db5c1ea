"""Model only what the scene needs: each rule of kernels.scene_needs, proven."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kernels import atmosphere, colour_space, quality_model, scene_needs, sky
from kernels.atmosphere import Atmosphere

# The default scene's camera: 35 mm lens on a 36 mm sensor (presets/scenes/skyline-sunset.toml).
DEFAULT_FOV = 2.0 * math.atan(18.0 / 35.0)

fovs = st.floats(min_value=0.02, max_value=3.0)
resolutions = st.integers(min_value=16, max_value=16384)


# ----- sky_texture_size -----------------------------------------------------------------
@settings(max_examples=200, deadline=None)
@given(fovs, resolutions)
def test_sky_texel_subtends_at_most_one_pixel_unless_capped(fov, resolution):
    width, height = scene_needs.sky_texture_size(fov, resolution)
    assert height * 2 == width
    assert scene_needs.SKY_TEXTURE_MIN_WIDTH <= width <= scene_needs.SKY_TEXTURE_MAX_WIDTH
    pixel = scene_needs.pixel_angle_rad(fov, resolution)
    if width < scene_needs.SKY_TEXTURE_MAX_WIDTH:
        assert 2.0 * math.pi / width <= pixel * (1 + 1e-12)   # texel in azimuth at the horizon
        assert math.pi / height <= pixel * (1 + 1e-12)        # texel in zenith angle


@settings(max_examples=200, deadline=None)
@given(fovs, st.integers(min_value=32, max_value=16384))
def test_halving_the_resolution_halves_the_texture_width(fov, resolution):
    uncapped = dict(min_width=256, max_width=1 << 20)
    full, _ = scene_needs.sky_texture_size(fov, resolution, **uncapped)
    half, _ = scene_needs.sky_texture_size(fov, resolution // 2, **uncapped)
    if half > 256 and full < 1 << 20:  # neither clamped
        # Both are the needed width rounded up to 256; halving the pixel count (more than) halves it.
        assert abs(half - full / 2) <= scene_needs.SKY_TEXTURE_MULTIPLE + 1e-9
    assert half <= full


@settings(max_examples=100, deadline=None)
@given(fovs, resolutions, st.integers(min_value=256, max_value=20000))
def test_sky_texture_never_exceeds_the_cap(fov, resolution, cap):
    width, height = scene_needs.sky_texture_size(fov, resolution, max_width=cap + cap % 2, min_width=2)
    assert width <= cap + cap % 2 and height == width // 2


def test_sky_texture_size_of_the_default_camera_from_geometry():
    # Central pixel: 2·atan(tan(fov/2)/W) = 2·atan((18/35)/1920); 2π over that is 11 728.6 texels,
    # rounded up to a multiple of 256: 11 776 — above the default cap of 8192.
    pixel = 2.0 * math.atan((18.0 / 35.0) / 1920)
    assert scene_needs.pixel_angle_rad(DEFAULT_FOV, 1920) == pytest.approx(pixel, rel=1e-12)
    assert 2 * math.pi / pixel == pytest.approx(11728.6, abs=0.1)
    assert scene_needs.sky_texture_size(DEFAULT_FOV, 1920, max_width=16384) == (11776, 5888)
    assert scene_needs.sky_texture_size(DEFAULT_FOV, 1920) == (8192, 4096)
    # 960 px: 5 864.3 texels needed → 23 × 256 = 5 888.
    assert scene_needs.sky_texture_size(DEFAULT_FOV, 960, max_width=16384) == (5888, 2944)


@pytest.mark.parametrize("kwargs, field", [
    (dict(horizontal_fov_rad=0.0, resolution_x_px=100), "horizontal_fov_rad"),
    (dict(horizontal_fov_rad=math.pi, resolution_x_px=100), "horizontal_fov_rad"),
    (dict(horizontal_fov_rad=1.0, resolution_x_px=0), "resolution_x_px"),
    (dict(horizontal_fov_rad=1.0, resolution_x_px=10.5), "resolution_x_px"),
    (dict(horizontal_fov_rad=float("nan"), resolution_x_px=10), "horizontal_fov_rad"),
    (dict(horizontal_fov_rad=1.0, resolution_x_px=10, min_width=1024, max_width=512), "min_width"),
])
def test_sky_texture_size_bad_input_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        scene_needs.sky_texture_size(**kwargs)


# ----- cloud_voxel_size_m ---------------------------------------------------------------
extents = st.floats(min_value=10.0, max_value=50000.0)
distances = st.floats(min_value=0.0, max_value=2e5)


@settings(max_examples=300, deadline=None)
@given(extents, distances, fovs, resolutions)
def test_cloud_voxel_projects_to_at_most_one_pixel_unless_memory_capped(extent, distance, fov, resolution):
    voxel = scene_needs.cloud_voxel_size_m(extent, distance, fov, resolution)
    assert extent / scene_needs.CLOUD_MAX_VOXELS_ACROSS * (1 - 1e-12) <= voxel
    assert voxel <= extent / scene_needs.CLOUD_MIN_VOXELS_ACROSS * (1 + 1e-12)
    if distance > 0:
        projected = scene_needs.projected_pixels(voxel, distance, fov, resolution)
        memory_capped = voxel >= extent / scene_needs.CLOUD_MAX_VOXELS_ACROSS * (1 - 1e-12)
        shape_capped = voxel <= extent / scene_needs.CLOUD_MIN_VOXELS_ACROSS * (1 + 1e-12)
        if not memory_capped:
            assert projected <= 1.0 + 1e-9
        if not shape_capped and not memory_capped:
            assert projected == pytest.approx(1.0, rel=1e-9)   # no finer than the camera resolves


@settings(max_examples=200, deadline=None)
@given(extents, distances, distances, fovs, resolutions)
def test_cloud_voxel_is_monotone_in_distance(extent, d1, d2, fov, resolution):
    near, far = sorted((d1, d2))
    assert scene_needs.cloud_voxel_size_m(extent, near, fov, resolution) <= \
        scene_needs.cloud_voxel_size_m(extent, far, fov, resolution)


def test_cloud_voxel_of_the_default_scene_from_geometry():
    # The nearest default cloud is ~5.8 km away; one pixel there: 5800·2·(18/35)/1920 = 3.107 m.
    assert scene_needs.cloud_voxel_size_m(2600.0, 5800.0, DEFAULT_FOV, 1920) == \
        pytest.approx(5800.0 * 2 * (18 / 35) / 1920, rel=1e-12)
    # Half the resolution: twice the voxel.
    assert scene_needs.cloud_voxel_size_m(2600.0, 5800.0, DEFAULT_FOV, 960) == \
        pytest.approx(2 * 5800.0 * 2 * (18 / 35) / 1920, rel=1e-12)
    # Camera inside the cloud: the finest allowed; very far: the coarsest that keeps the shape.
    assert scene_needs.cloud_voxel_size_m(2600.0, 0.0, DEFAULT_FOV, 1920) == pytest.approx(2600.0 / 1024)
    assert scene_needs.cloud_voxel_size_m(2600.0, 1e7, DEFAULT_FOV, 1920) == pytest.approx(2600.0 / 32)


@pytest.mark.parametrize("kwargs, field", [
    (dict(cloud_extent_m=-1.0), "cloud_extent_m"),
    (dict(distance_m=-5.0), "distance_m"),
    (dict(distance_m=float("inf")), "distance_m"),
    (dict(pixels_per_voxel=0.0), "pixels_per_voxel"),
    (dict(resolution_x_px=0), "resolution_x_px"),
])
def test_cloud_voxel_bad_input_names_the_field(kwargs, field):
    arguments = dict(cloud_extent_m=800.0, distance_m=1000.0, horizontal_fov_rad=1.0, resolution_x_px=100)
    arguments.update(kwargs)
    with pytest.raises(ValueError, match=field):
        scene_needs.cloud_voxel_size_m(**arguments)


# ----- negligible_species ---------------------------------------------------------------
@pytest.fixture(scope="module")
def scene_sky():
    model, situations = quality_model.measurement_situations()
    return model


# Removing ozone (300 DU) changes the noon sky by τ_O3 along the sun path, ~0.03 × 1.15 air
# masses ≈ 3.5 % (measured below); at a 3° sun the path crosses the ozone layer ~10× more
# obliquely and the change is ~40 %.  A 5 % tolerance (one ΔE-visible step in luminance) lies
# above the first with the safety factor 1.25 (4.4 %) and an order of magnitude below the second.
OZONE_TOLERANCE = 0.05


def test_ozone_is_negligible_at_noon_and_not_at_low_sun(scene_sky):
    noon, low = sky.sun_direction(60.0, 258.0), sky.sun_direction(3.0, 258.0)
    effects_noon = scene_needs.species_effects(scene_sky, noon)
    effects_low = scene_needs.species_effects(scene_sky, low)
    message = f"effects (max relative luminance change) at 60°: {effects_noon}, at 3°: {effects_low}"
    assert "ozone" in scene_needs.negligible_species(scene_sky, noon, tolerance=OZONE_TOLERANCE), message
    assert "ozone" not in scene_needs.negligible_species(scene_sky, low, tolerance=OZONE_TOLERANCE), message
    assert 0.02 < effects_noon["ozone"] < 0.05, message
    assert effects_low["ozone"] > 0.2, message


@pytest.mark.parametrize("elevation", [90.0, 60.0, 20.0, 3.0, 0.0, -4.0])
def test_air_is_never_negligible(scene_sky, elevation):
    sun = sky.sun_direction(elevation, 258.0)
    effects = scene_needs.species_effects(scene_sky, sun)
    assert "air" not in scene_needs.negligible_species(scene_sky, sun, tolerance=0.5), effects
    assert effects["air"] > 0.5, effects


def _with_extra_species(base, extra):
    data = base.to_dict()
    data["species"].append(extra)
    return Atmosphere.from_dict(data)


@pytest.mark.parametrize("extra", [
    {"name": "dust", "scattering": {"type": "constant", "value_per_m": 1e-4},
     "absorption": {"type": "constant", "value_per_m": 1e-4}, "phase": {"type": "isotropic"},
     "density": [{"scale_height_m": 2000.0}], "density_multiplier": 0.0},
    {"name": "nothing", "scattering": {"type": "zero"}, "absorption": {"type": "zero"},
     "phase": {"type": "isotropic"}, "density": [{"scale_height_m": 2000.0}]},
    {"name": "empty_layer", "scattering": {"type": "constant", "value_per_m": 1e-4},
     "absorption": {"type": "zero"}, "phase": {"type": "isotropic"}, "density": [{"constant_term": 0.0}]},
], ids=["multiplier-0", "zero-coefficients", "zero-profile"])
@pytest.mark.parametrize("elevation", [60.0, 3.0, -4.0])
def test_a_zero_density_species_is_always_negligible(scene_sky, extra, elevation):
    model = _with_extra_species(scene_sky, extra)
    sun = sky.sun_direction(elevation, 258.0)
    effects = scene_needs.species_effects(model, sun)
    assert effects[extra["name"]] == 0.0, effects
    assert extra["name"] in scene_needs.negligible_species(model, sun, tolerance=0.0), effects


def test_coarse_effect_is_within_ten_percent_of_the_converged_effect(scene_sky):
    """The bound negligible_species relies on: the coarse bake's estimate of a species'
    effect against the converged reference (96 wavelengths, 256 steps, no LUT)."""
    directions = scene_needs.visible_sky_directions(10, 10)
    wavelengths = np.linspace(360.0, 830.0, quality_model.REFERENCE_WAVELENGTH_COUNT)
    weights = colour_space.cmf_weights(wavelengths)[1]
    report = []
    for elevation in (60.0, 3.0, -4.0):
        sun = sky.sun_direction(elevation, 258.0)

        def luminance(model):
            return sky.spectral_radiance(model, wavelengths, directions, sun, 0.0,
                                         view_steps=quality_model.REFERENCE_VIEW_STEPS,
                                         sun_transmittance="direct",
                                         sun_steps=quality_model.REFERENCE_SUN_STEPS, backend="numpy",
                                         multiple_scattering="off") @ weights

        full = luminance(scene_sky)
        floor = quality_model.RELATIVE_FLOOR * full.mean()
        coarse = scene_needs.species_effects(scene_sky, sun, directions=directions)
        for name in ("ozone", "aerosol"):
            without = luminance(scene_sky.with_density_multipliers({name: 0.0}))
            converged = float(np.max(np.abs(without - full) / np.maximum(full, floor)))
            report.append((elevation, name, coarse[name], converged))
    for elevation, name, coarse, converged in report:
        assert abs(coarse - converged) <= 0.10 * converged, report
        assert scene_needs.COARSE_EFFECT_SAFETY * coarse >= converged, report


def test_negligible_species_tolerance_is_validated(scene_sky):
    with pytest.raises(ValueError, match="tolerance"):
        scene_needs.negligible_species(scene_sky, sky.sun_direction(30, 0), tolerance=-0.1)
    with pytest.raises(ValueError, match="tolerance"):
        scene_needs.negligible_species(scene_sky, sky.sun_direction(30, 0), tolerance=float("nan"))


# ----- choose_sky_quality ---------------------------------------------------------------
@pytest.fixture(scope="module")
def measured():
    return quality_model.load_measured_sky_errors()


@pytest.fixture(scope="module")
def references():
    """A small reference bake: the first 150 of the bench's error directions per situation."""
    model, situations = quality_model.measurement_situations()
    out = []
    for name, elevation, azimuth in situations:
        sun = sky.sun_direction(elevation, azimuth)
        rows, cols = quality_model.reference_pixels(150, sun)
        reference = quality_model.reference_sky_rgb(model, sun, quality_model.pixel_directions(rows, cols))
        out.append((name, sun, rows, cols, reference))
    return model, out


def _best_combined_error():
    """The smallest measured relative_max (with ΔE00 ≤ 1) of a whole sky: single plus multiple
    scattering (the multiple-scattering part alone is measured at 2.1 % at the default scene's
    twilight horizon, so sky tolerances are multiples of this floor)."""
    combined = scene_needs.combined_rows(quality_model.load_measured_sky_errors(),
                                         quality_model.load_measured_multiple_scattering_errors())
    return min(r["relative_max"] for r in combined if r["delta_e_max"] <= scene_needs.MAX_DELTA_E)


@pytest.mark.parametrize("factor", [1.3, 2.0, 4.0])
def test_chosen_sky_quality_meets_the_tolerance_when_remeasured(references, factor):
    model, situations = references
    tolerance = factor * _best_combined_error()
    choice = scene_needs.choose_sky_quality(tolerance)
    assert choice["expected_error"] <= tolerance
    # The single-scattering part is re-measured here against its converged reference (with
    # multiple scattering off on both sides); the multiple-scattering part adds its own measured
    # error (against a converged accurate solution: bench/tradeoffs_ms.py), and the two add at most.
    settings_ = quality_model.SkySettings(choice["wavelengths"], choice["view_steps"], choice["table"], "off")
    width, height = quality_model.ERROR_IMAGE_SIZE
    measured_errors = {}
    for name, sun, rows, cols, reference in situations:
        image = sky.bake_equirect(model, sun, width, height, **settings_.bake_arguments()).image
        errors = quality_model.sky_errors(image[rows, cols], reference, quality_model.display_exposure(reference))
        measured_errors[name] = errors["relative_max"]
        assert errors["delta_e_max"] <= scene_needs.MAX_DELTA_E, (name, choice, errors)
    assert max(measured_errors.values()) + choice["multiple_scattering_error"] <= tolerance, (choice, measured_errors)
    assert choice["multiple_scattering"] == "accurate"      # "off" and "fast" are measured above 5 %
    # The per-situation choice, re-measured in its own situation.
    for name, sun, rows, cols, reference in situations:
        own = scene_needs.choose_sky_quality(tolerance, situation=name)
        own_settings = quality_model.SkySettings(own["wavelengths"], own["view_steps"], own["table"], "off")
        image = sky.bake_equirect(model, sun, width, height, **own_settings.bake_arguments()).image
        errors = quality_model.sky_errors(image[rows, cols], reference, quality_model.display_exposure(reference))
        assert errors["relative_max"] <= tolerance, (name, own, errors)
        assert errors["delta_e_max"] <= scene_needs.MAX_DELTA_E, (name, own, errors)


@settings(max_examples=200, deadline=None)
@given(st.floats(min_value=1e-4, max_value=10.0), st.floats(min_value=1e-4, max_value=10.0),
       st.sampled_from(["relative_max", "relative_mean", "delta_e_max", "delta_e_mean"]),
       st.sampled_from([None, 0.5, 1.0, 3.0]))
def test_a_looser_tolerance_never_costs_more(measured, a, b, metric, max_delta_e):
    tight, loose = sorted((a, b))
    try:
        tight_choice = scene_needs.choose_sky_quality(tight, metric=metric, max_delta_e=max_delta_e,
                                                      measured=measured)
    except ValueError:
        return  # unreachable tolerance: nothing to compare
    loose_choice = scene_needs.choose_sky_quality(loose, metric=metric, max_delta_e=max_delta_e,
                                                  measured=measured)
    assert loose_choice["seconds"] <= tight_choice["seconds"]
    assert tight_choice["expected_error"] <= tight and loose_choice["expected_error"] <= loose


@pytest.mark.parametrize("factor", [1.05, 1.5, 3.0])
def test_a_single_situation_never_costs_more_than_the_worst_case(measured, factor):
    tolerance = factor * _best_combined_error()
    worst = scene_needs.choose_sky_quality(tolerance, measured=measured)
    for name in ("sunset", "midday", "twilight"):
        choice = scene_needs.choose_sky_quality(tolerance, situation=name, measured=measured)
        assert choice["seconds"] <= worst["seconds"]
        row = next(r for r in measured if (r["wavelengths"], r["view_steps"], r["table"]) ==
                   (choice["wavelengths"], choice["view_steps"], choice["table"]))
        assert row[f"relative_max_{name}"] <= tolerance
    with pytest.raises(ValueError, match="situation"):
        scene_needs.choose_sky_quality(tolerance, situation="dawn", measured=measured)


def test_choice_is_the_cheapest_within_tolerance(measured):
    for tolerance in (0.01, 0.02, 0.05, 0.1, 0.5):
        try:
            choice = scene_needs.choose_sky_quality(tolerance, measured=measured)
        except ValueError:
            continue
        # Every single-scattering row with every multiple-scattering row: their errors and times add.
        combined = scene_needs.combined_rows(measured, quality_model.load_measured_multiple_scattering_errors())
        within = [row for row in combined if row["relative_max"] <= tolerance and row["delta_e_max"] <= 1.0]
        assert choice["seconds"] == min(row["seconds_c"] for row in within)
        assert choice["expected_error"] >= choice["multiple_scattering_error"] > 0
        # Without the colour condition the luminance alone may pick fewer wavelengths, never more time.
        blind = scene_needs.choose_sky_quality(tolerance, max_delta_e=None, measured=measured)
        assert blind["seconds"] <= choice["seconds"]


def test_the_colour_condition_rejects_few_wavelengths(measured):
    # 4 wavelengths can match the midday luminance within 5 % but not its colour.
    blind = scene_needs.choose_sky_quality(0.05, situation="midday", max_delta_e=None, measured=measured)
    seeing = scene_needs.choose_sky_quality(0.05, situation="midday", measured=measured)
    row = next(r for r in measured if (r["wavelengths"], r["view_steps"], r["table"]) ==
               (seeing["wavelengths"], seeing["view_steps"], seeing["table"]))
    assert row["delta_e_max_midday"] <= 1.0
    assert seeing["wavelengths"] >= blind["wavelengths"]
    assert seeing["wavelengths"] >= 8, seeing


def test_unreachable_tolerance_is_refused_naming_it(measured):
    best = min(row["relative_max"] for row in measured)
    with pytest.raises(ValueError, match="tolerance.*best measured"):
        scene_needs.choose_sky_quality(best / 2, measured=measured)
    with pytest.raises(ValueError, match="tolerance"):
        scene_needs.choose_sky_quality(0.0)
    with pytest.raises(ValueError, match="metric"):
        scene_needs.choose_sky_quality(0.1, metric="speed")


def test_measured_table_covers_the_three_situations_and_the_grid(measured):
    import tomllib
    with open(quality_model.MEASURED_SKY_ERRORS_PATH, "rb") as handle:
        meta = tomllib.load(handle)["meta"]
    assert [item.split()[0] for item in meta["situations"]] == ["sunset", "midday", "twilight"]
    for row in measured:
        worst = max(row[f"relative_max_{name}"] for name in ("sunset", "midday", "twilight"))
        assert row["relative_max"] == pytest.approx(worst)
        assert 0 <= row["relative_mean"] <= row["relative_max"]
        assert row["seconds_c"] > 0
