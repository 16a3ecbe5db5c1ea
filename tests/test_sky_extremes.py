"""Property sweeps of the sky kernel's extremes (see docs/NUMERICS.md, "Sky: extremes").

Sun elevation −30°..90° (and exactly 0°), observer 0..200 km (above the top of the
atmosphere), density multipliers 0..1000×, the ends of the spectrum (360 and 830 nm),
1..1024 march steps, view rays exactly at and around the horizon: radiance stays finite
and non-negative; transmittance stays in [0, 1] and never increases along a ray; the
single-scattered sky never delivers more irradiance than the sun; the sun reddens
monotonically as it sets.
"""
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kernels import atmosphere, colour_space, sky

# Single scattering: these tests check the single-scattering march (see conftest.single_scattering).
pytestmark = pytest.mark.usefixtures("single_scattering")

BASE = atmosphere.load_preset("earth-clear")
SPECTRUM_ENDS = np.array([360.0, 555.0, 830.0])

elevations = st.one_of(st.just(0.0), st.just(-30.0), st.just(90.0), st.floats(-30.0, 90.0))
altitudes = st.one_of(st.just(0.0), st.just(100e3), st.just(200e3), st.floats(0.0, 200e3))
multipliers = st.one_of(st.just(0.0), st.just(1000.0), st.floats(0.0, 1000.0))
EXAMPLES = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def horizon_views(altitude_m):
    """Views exactly at, just above and just below the geometric and the ground horizon."""
    r0 = BASE.planet_radius_m + altitude_m
    dip = math.acos(min(1.0, BASE.planet_radius_m / r0))  # ground horizon below the geometric one
    views = []
    for elevation in (0.0, 1e-9, -1e-9, 1e-4, -1e-4, -dip, -dip + 1e-9, -dip - 1e-9, 90.0, -90.0, 5.0, -5.0):
        elevation_deg = elevation if abs(elevation) >= 1 else math.degrees(elevation)
        for azimuth in (0.0, 90.0, 250.0):
            views.append(sky.sun_direction(max(-90.0, min(90.0, elevation_deg)), azimuth))
    return np.array(views)


def model_with(air, aerosol, ozone):
    return BASE.with_density_multipliers({"air": air, "aerosol": aerosol, "ozone": ozone})


@EXAMPLES
@given(elevation=elevations, altitude=altitudes, air=multipliers, aerosol=multipliers, ozone=multipliers,
       steps=st.integers(1, 1024))
def test_radiance_is_finite_and_non_negative(elevation, altitude, air, aerosol, ozone, steps):
    model = model_with(air, aerosol, ozone)
    radiance = sky.spectral_radiance(model, SPECTRUM_ENDS, horizon_views(altitude),
                                     sky.sun_direction(elevation, 30.0), altitude, view_steps=steps)
    assert np.all(np.isfinite(radiance)) and np.all(radiance >= 0.0)


@settings(max_examples=15, deadline=None)
@given(elevation=elevations, altitude=altitudes, air=multipliers, aerosol=multipliers)
def test_numpy_path_is_finite_and_non_negative_too(elevation, altitude, air, aerosol):
    model = model_with(air, aerosol, 1.0)
    radiance = sky.spectral_radiance(model, SPECTRUM_ENDS, horizon_views(altitude),
                                     sky.sun_direction(elevation, 30.0), altitude, view_steps=8, backend="numpy")
    assert np.all(np.isfinite(radiance)) and np.all(radiance >= 0.0)


@EXAMPLES
@given(altitude=altitudes, air=multipliers, aerosol=multipliers, ozone=multipliers,
       steps=st.integers(1, 256), elevation=st.one_of(st.just(0.0), st.floats(-90.0, 90.0)))
def test_transmittance_in_unit_interval_and_non_increasing_with_path_length(altitude, air, aerosol, ozone, steps,
                                                                          elevation):
    model = model_with(air, aerosol, ozone)
    view = sky.sun_direction(elevation, 0.0)[None, :]
    distances = np.array([0.0, 1.0, 100.0, 1e3, 1e4, 5e4, 2e5, 1e6, 1e7])
    along = sky.transmittance(model, SPECTRUM_ENDS, altitude, view, distance_m=distances, steps=steps)[0]
    assert np.all(np.isfinite(along)) and np.all(along >= 0.0) and np.all(along <= 1.0)
    assert np.all(np.diff(along, axis=0) <= 0.0)
    assert np.all(along[0] == 1.0)
    total = sky.transmittance(model, SPECTRUM_ENDS, altitude, view, steps=steps)[0]
    assert np.all(total >= 0.0) and np.all(total <= 1.0)


@settings(max_examples=20, deadline=None)
@given(elevation=elevations, altitude=altitudes, air=multipliers, aerosol=multipliers)
def test_sky_irradiance_never_exceeds_the_suns(elevation, altitude, air, aerosol):
    model = model_with(air, aerosol, 1.0)
    sun_dir = sky.sun_direction(elevation, 30.0)
    bake = sky.bake_equirect(model, sun_dir, 64, 32, altitude_m=altitude, wavelengths=np.linspace(360, 830, 8),
                             view_steps=16)
    solar = colour_space.cmf_weights(np.linspace(360, 830, 8))[1] @ BASE.sun.irradiance_w_m2_nm(
        np.linspace(360, 830, 8))
    assert np.all(np.isfinite(bake.image)) and np.all(bake.image >= 0.0)
    assert 0.0 <= bake.sky_irradiance_w_m2 <= solar
    assert 0.0 <= bake.sun.irradiance_w_m2 <= solar * (1 + 1e-12)


def test_the_sun_reddens_monotonically_as_it_sets():
    wavelengths = np.linspace(360, 830, 32)
    chromaticity_x, red_over_green, strengths = [], [], []
    for elevation in (90.0, 60.0, 30.0, 15.0, 8.0, 4.0, 2.0, 1.0, 0.5, 0.25, 0.0):
        lamp = sky.atmosphere_sun(BASE, sky.sun_direction(elevation, 0.0), 0.0, wavelengths, "Linear Rec.709")
        xyz = colour_space.spectral_to_xyz(lamp.spectral_irradiance_w_m2_nm, wavelengths)
        chromaticity_x.append(xyz[0] / xyz.sum())
        red, green, blue = lamp.color_rgb
        assert min(red, green, blue) >= 0.0  # out-of-gamut blue is clipped, never negative
        red_over_green.append(red / green)
        strengths.append(lamp.irradiance_w_m2)
    assert all(b > a for a, b in zip(chromaticity_x, chromaticity_x[1:])), chromaticity_x
    assert all(b > a for a, b in zip(red_over_green, red_over_green[1:])), red_over_green
    assert all(b < a for a, b in zip(strengths, strengths[1:])) and strengths[-1] > 0.0
    # below the horizon at sea level the sun is gone
    assert sky.atmosphere_sun(BASE, sky.sun_direction(-0.5, 0.0), 0.0, wavelengths, "Linear Rec.709").irradiance_w_m2 == 0.0


def test_zero_density_sky_is_black_and_sun_unattenuated():
    model = model_with(0.0, 0.0, 0.0)
    radiance = sky.spectral_radiance(model, SPECTRUM_ENDS, horizon_views(0.0), sky.sun_direction(20.0, 0.0), 0.0)
    assert np.all(radiance[horizon_views(0.0)[:, 2] > 1e-6] == 0.0)
    assert np.all(sky.transmittance(model, SPECTRUM_ENDS, 0.0, [[0.0, 0.0, 1.0]]) == 1.0)


def test_observer_above_the_atmosphere_sees_black_space_overhead_and_a_lit_limb():
    sun_dir = sky.sun_direction(0.0, 0.0)
    # from 200 km the ground horizon dips 14.1°; a view 13° down grazes the air at ~32 km
    views = np.array([[0.0, 0.0, 1.0], [0.0, math.cos(math.radians(13)), -math.sin(math.radians(13))],
                      [0.0, 0.0, -1.0]])
    radiance = sky.spectral_radiance(BASE, SPECTRUM_ENDS, views, sun_dir, 200e3)
    assert np.all(radiance[0] == 0.0)
    assert radiance[1, 1] > 0.0  # the limb, looking down through the atmosphere toward the sun side


def test_optical_depth_correction_one_is_identity_and_below_one_brightens():
    sun_dir = sky.sun_direction(10.0, 0.0)
    views = np.array([[0.0, 0.95, 0.31], [0.0, -0.95, 0.31]])
    base = sky.spectral_radiance(BASE, SPECTRUM_ENDS, views, sun_dir, 0.0)
    same = sky.spectral_radiance(BASE.with_optical_depth_correction(1.0), SPECTRUM_ENDS, views, sun_dir, 0.0)
    brighter = sky.spectral_radiance(BASE.with_optical_depth_correction(0.5), SPECTRUM_ENDS, views, sun_dir, 0.0)
    np.testing.assert_array_equal(base, same)
    assert np.all(brighter > base)


def test_progress_is_reported_and_oversized_bakes_are_refused():
    calls = []
    sky.bake_equirect(BASE, sky.sun_direction(30, 0), 32, 16, progress=lambda f, m: calls.append((f, m)))
    fractions = [f for f, _ in calls]
    assert fractions[0] == 0.0 and fractions[-1] == 1.0 and fractions == sorted(fractions)
    with pytest.raises(MemoryError, match="bytes"):
        sky.bake_equirect(BASE, sky.sun_direction(30, 0), 60000, 30000)
    with pytest.raises(ValueError, match=r"width: must lie in \[2, 65536\]"):
        sky.bake_equirect(BASE, sky.sun_direction(30, 0), 400000, 200000)
    with pytest.raises(ValueError, match="altitude_m"):
        sky.bake_equirect(BASE, sky.sun_direction(30, 0), 32, 16, altitude_m=-1.0)
    with pytest.raises(ValueError, match="sun_dir"):
        sky.bake_equirect(BASE, [0.0, 0.0, 0.0], 32, 16)
    with pytest.raises(ValueError, match="wavelengths"):
        sky.spectral_radiance(BASE, [300.0], [[0, 0, 1]], [0, 0, 1], 0.0)
