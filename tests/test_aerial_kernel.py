"""Aerial perspective kernel: closed forms, limits and bad input (kernels.sky.aerial)."""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from kernels import atmosphere, sky, spectra
from kernels.atmosphere import Atmosphere
from kernels.sky import aerial

# The segment integral against single-scattering references and closed forms: kernel calls
# without ``multiple_scattering`` get "off" (conftest.single_scattering); the tests that add the
# sky's multiple scattering name it.
pytestmark = pytest.mark.usefixtures("single_scattering")

WAVELENGTHS = spectra.default_wavelengths_nm(16)
EARTH = atmosphere.load_preset("earth-clear").with_density_multipliers({"aerosol": 1.5})


def horizontal(azimuth_deg, elevation_deg=0.0):
    a, e = math.radians(azimuth_deg), math.radians(elevation_deg)
    return np.array([math.sin(a) * math.cos(e), math.cos(a) * math.cos(e), math.sin(e)])


FLAT_RADIUS = 1e8   # the largest planet an atmosphere preset may have


def slab(sigma_s=2e-4, sigma_a=5e-5, top=10e3, sun_value=1.7):
    """A homogeneous slab: constant density up to ``top`` over a nearly flat planet."""
    return Atmosphere.from_dict({
        "name": "slab", "planet_radius_m": FLAT_RADIUS, "top_altitude_m": top, "ground_albedo": 0.0,
        "sun": {"spectrum": {"type": "constant", "value": sun_value}, "angular_diameter_deg": 0.5},
        "species": [{"name": "haze", "scattering": {"type": "constant", "value_per_m": sigma_s},
                     "absorption": {"type": "constant", "value_per_m": sigma_a}, "phase": {"type": "isotropic"},
                     "density": [{"constant_term": 1.0}]}]})


def test_zero_distance_gives_unit_transmittance_and_no_inscatter():
    directions = np.array([horizontal(a, e) for a, e in ((0, 0), (90, 30), (200, -5), (258, 89), (10, -89))])
    result = aerial.aerial_perspective(EARTH, WAVELENGTHS, (5.0, -3.0, 30.0), directions, [0.0, 0.0],
                                       sky.sun_direction(3.0, 258.0))
    assert np.all(result.transmittance == 1.0) and np.all(result.transmittance_rgb == 1.0)
    assert np.all(result.inscattered_radiance == 0.0) and np.all(result.inscattered_rgb == 0.0)
    assert result.transmittance.shape == (5, 2, WAVELENGTHS.size)
    assert result.inscattered_rgb.shape == (5, 2, 3)


@pytest.mark.parametrize("elevation", [3.0, 30.0])
def test_infinite_horizontal_segment_is_the_horizon_sky(elevation):
    """L_in(d → ∞) along a horizontal ray is the sky radiance at the horizon (both converged)."""
    sun = sky.sun_direction(elevation, 258.0)
    directions = np.array([horizontal(a) for a in (258.0, 168.0, 78.0)])
    result = aerial.aerial_perspective(EARTH, WAVELENGTHS, (0, 0, 30.0), directions, [1e5, 1e7, np.inf], sun,
                                       steps=512)
    reference = sky.spectral_radiance(EARTH, WAVELENGTHS, directions, sun, 30.0, view_steps=512,
                                      include_ground=False)
    for column in (1, 2):   # beyond the top of the atmosphere and ∞: the whole ray
        np.testing.assert_allclose(result.inscattered_radiance[:, column], reference, rtol=2e-4)
    # 100 km is most of the horizontal ray (the air is thin 800 m up, where it rises to), not more.
    assert np.all(result.inscattered_radiance[:, 0] <= reference * (1 + 1e-3))
    assert np.all(result.inscattered_radiance[:, 0] > 0.7 * reference)


def slab_reference(sigma_s, sigma, top, e_sun, z0, view, sun, distances, samples=400001):
    """L_in of a homogeneous slab: σ_s·P·E·∫₀ᵈ e^{−σt}·e^{−σ ℓ_sun(t)} dt with the exact
    spherical path ℓ_sun(t) from the point at t to the top along the sun, by Simpson's rule
    on a fine grid (independent of the kernel's quadrature)."""
    r0 = FLAT_RADIUS + z0
    out = []
    for d in distances:
        t = np.linspace(0.0, d, samples)
        point = np.array([0.0, 0.0, r0])[None, :] + t[:, None] * view[None, :]
        r = np.linalg.norm(point, axis=1)
        mu_sun = point @ sun / r
        top_r = FLAT_RADIUS + top
        path = -r * mu_sun + np.sqrt(np.maximum(r * r * (mu_sun * mu_sun - 1.0) + top_r * top_r, 0.0))
        integrand = np.exp(-sigma * t) * np.exp(-sigma * path)
        h = d / (samples - 1)
        out.append(h / 3 * (integrand[0] + integrand[-1] + 4 * integrand[1:-1:2].sum() + 2 * integrand[2:-1:2].sum()))
    return sigma_s / (4 * math.pi) * e_sun * np.array(out)


def test_multiple_scattering_is_the_skys_own():
    """With the sky's multiple scattering ("fast": Hillaire 2020's Ψ_ms, through the one
    source function), L_in(∞) along the horizon is the multiply-scattering sky, and every
    finite segment gets more light than single scattering alone."""
    sun = sky.sun_direction(10.0, 258.0)
    directions = np.array([horizontal(a) for a in (258.0, 78.0)])
    distances = [2000.0, 20000.0, np.inf]
    with_ms = aerial.aerial_perspective(EARTH, WAVELENGTHS, (0, 0, 30.0), directions, distances, sun, steps=256,
                                        multiple_scattering="fast")
    single = aerial.aerial_perspective(EARTH, WAVELENGTHS, (0, 0, 30.0), directions, distances, sun, steps=256)
    reference = sky.spectral_radiance(EARTH, WAVELENGTHS, directions, sun, 30.0, view_steps=256,
                                      include_ground=False, multiple_scattering="fast")
    np.testing.assert_allclose(with_ms.inscattered_radiance[:, -1], reference, rtol=3e-3)
    assert np.all(with_ms.inscattered_radiance > single.inscattered_radiance)
    np.testing.assert_array_equal(with_ms.transmittance, single.transmittance)


def test_homogeneous_slab_horizontal_ray_matches_the_closed_form():
    """Constant density: T = e^{−σd} exactly; along a horizontal ray the sun's path hardly
    changes, so L = σ_s·P·E·e^{−σ(H − z)/μ_s}·(1 − e^{−σd})/σ (the curvature of a 10⁸ m planet
    moves it by 2e-4), and the kernel agrees with the exact-geometry integral to 1e-6."""
    sigma_s, sigma_a, top, e_sun, z0 = 2e-4, 5e-5, 10e3, 1.7, 2000.0
    sigma = sigma_s + sigma_a
    sun = sky.sun_direction(40.0, 0.0)
    view = horizontal(90.0)
    d = np.array([10.0, 300.0, 2500.0, 12000.0])
    result = aerial.aerial_perspective(slab(sigma_s, sigma_a, top, e_sun), WAVELENGTHS, (0, 0, z0),
                                       [view], d, sun, steps=64, sun_transmittance="direct")
    transmittance = np.exp(-sigma * d)
    np.testing.assert_allclose(result.transmittance[0], transmittance[:, None].repeat(WAVELENGTHS.size, 1),
                               rtol=1e-9)
    flat = sigma_s / (4 * math.pi) * e_sun * math.exp(-sigma * (top - z0) / sun[2]) * (1 - transmittance) / sigma
    np.testing.assert_allclose(result.inscattered_radiance[0, :, 0], flat, rtol=5e-4)
    exact = slab_reference(sigma_s, sigma, top, e_sun, z0, view, sun, d)
    np.testing.assert_allclose(result.inscattered_radiance[0, :, 0], exact, rtol=1e-6)


def test_homogeneous_slab_slanted_ray_converges_to_the_closed_form():
    """A ray rising at μ: the sun's path shortens along it, L ≈ σ_s P E e^{−σ(H−z)/μ_s}(1 − e^{−ad})/a
    with a = σ(1 − μ/μ_s); the midpoint quadrature converges to the exact-geometry integral
    at second order (×4 per doubling)."""
    sigma_s, sigma_a, top, e_sun, z0 = 2e-4, 0.0, 10e3, 1.0, 500.0
    sigma = sigma_s + sigma_a
    sun = sky.sun_direction(25.0, 0.0)
    view = horizontal(180.0, 12.0)
    d = np.array([4000.0, 9000.0])
    rate = sigma * (1.0 - view[2] / sun[2])
    flat = sigma_s / (4 * math.pi) * e_sun * math.exp(-sigma * (top - z0) / sun[2]) * (1 - np.exp(-rate * d)) / rate
    exact = slab_reference(sigma_s, sigma, top, e_sun, z0, view, sun, d)
    np.testing.assert_allclose(exact, flat, rtol=1e-3)   # the flat closed form, to curvature
    errors = []
    for steps in (16, 32, 64):
        result = aerial.aerial_perspective(slab(sigma_s, sigma_a, top, e_sun), WAVELENGTHS[:2], (0, 0, z0),
                                           [view], d, sun, steps=steps, sun_transmittance="direct")
        np.testing.assert_allclose(result.transmittance[0, :, 0], np.exp(-sigma * d), rtol=1e-9)
        errors.append(np.max(np.abs(result.inscattered_radiance[0, :, 0] / exact - 1)))
    assert errors[-1] < 2e-4
    assert errors[0] / errors[1] > 3.0 and errors[1] / errors[2] > 3.0


@settings(max_examples=25, deadline=None)
@given(st.floats(-10.0, 60.0), st.floats(0.0, 360.0), st.floats(-20.0, 80.0), st.floats(0.0, 360.0),
       st.floats(0.0, 3000.0), st.lists(st.floats(0.0, 2e5), min_size=2, max_size=6))
def test_inscatter_grows_and_transmittance_falls_with_distance(sun_elevation, sun_azimuth, view_elevation,
                                                               view_azimuth, altitude, distances):
    distances = np.sort(np.asarray(distances))
    result = aerial.aerial_perspective(EARTH, WAVELENGTHS, (0, 0, altitude),
                                       [horizontal(view_azimuth, view_elevation)], distances,
                                       sky.sun_direction(sun_elevation, sun_azimuth), steps=16)
    for spectral, rgb in ((result.transmittance, result.transmittance_rgb),
                          (result.inscattered_radiance, result.inscattered_rgb)):
        assert np.all(np.isfinite(spectral)) and np.all(np.isfinite(rgb))
    assert np.all(np.diff(result.transmittance, axis=1) <= 0)
    assert np.all(np.diff(result.transmittance_rgb, axis=1) <= 1e-15)
    assert np.all((result.transmittance >= 0) & (result.transmittance <= 1))
    assert np.all(np.diff(result.inscattered_radiance, axis=1) >= 0)
    assert np.all(result.inscattered_radiance >= 0)


def test_distances_in_any_order_give_the_same_values():
    sun = sky.sun_direction(10.0, 200.0)
    directions = [horizontal(180.0, 2.0), horizontal(30.0, -1.0)]
    ordered = aerial.aerial_perspective(EARTH, WAVELENGTHS, (0, 0, 30), directions, [500, 2000, 8000], sun)
    shuffled = aerial.aerial_perspective(EARTH, WAVELENGTHS, (0, 0, 30), directions, [8000, 500, 2000], sun)
    np.testing.assert_array_equal(shuffled.transmittance[:, [1, 2, 0]], ordered.transmittance)
    np.testing.assert_array_equal(shuffled.inscattered_radiance[:, [1, 2, 0]], ordered.inscattered_radiance)


def test_rgb_transmittance_is_a_weighted_mean_of_the_spectrum():
    sun = sky.sun_direction(3.0, 258.0)
    result = aerial.aerial_perspective(EARTH, WAVELENGTHS, (0, 0, 30), [horizontal(258.0)], [2e4], sun)
    spectral = result.transmittance[0, 0]
    assert np.all(result.transmittance_rgb >= spectral.min()) and np.all(result.transmittance_rgb <= spectral.max())
    red, green, blue = result.transmittance_rgb[0, 0]
    assert red > green > blue   # Rayleigh and aerosol extinction both fall with wavelength


@pytest.mark.parametrize("field, kwargs, message", [
    ("distances_m", {"distances_m": [100.0, -1.0]}, "distances_m: must be >= 0"),
    ("distances_m", {"distances_m": [np.nan]}, "distances_m: must not be NaN"),
    ("distances_m", {"distances_m": []}, "distances_m: expected a non-empty"),
    ("distances_m", {"distances_m": "far"}, "distances_m: expected numbers"),
    ("directions", {"directions": [[np.nan, 0.0, 1.0]]}, "directions: directions must be finite"),
    ("directions", {"directions": [[0.0, 0.0]]}, "directions: expected shape (N, 3)"),
    ("camera_pos_m", {"camera_pos_m": (0.0, 0.0, -5.0)}, "camera_pos_m: the camera is below the ground"),
    ("camera_pos_m", {"camera_pos_m": (0.0, np.inf, 5.0)}, "camera_pos_m: expected a finite 3-vector"),
    ("sun_dir", {"sun_dir": (0.0, 0.0, np.nan)}, "sun_dir: must be finite"),
    ("steps", {"steps": 0}, "steps: must be >= 1"),
    ("multiple_scattering", {"multiple_scattering": "magic"}, "multiple_scattering:"),
])
def test_bad_values_are_refused_naming_the_argument(field, kwargs, message):
    arguments = {"atmosphere": EARTH, "wavelengths_nm": WAVELENGTHS, "camera_pos_m": (0.0, 0.0, 30.0),
                 "directions": [horizontal(0.0)], "distances_m": [100.0], "sun_dir": sky.sun_direction(10, 0)}
    arguments.update(kwargs)
    with pytest.raises(ValueError) as caught:
        aerial.aerial_perspective(**arguments)
    assert str(caught.value).startswith(message)
