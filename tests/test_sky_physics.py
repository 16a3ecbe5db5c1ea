"""Physics of the single-scattering sky against closed forms and limits (NumPy reference path)."""
import math

import numpy as np
import pytest

from kernels import atmosphere, phase, sky
from kernels.atmosphere import Atmosphere

# Single scattering: these tests check the single-scattering march (see conftest.single_scattering).
pytestmark = pytest.mark.usefixtures("single_scattering")

R = 6360e3
TOP = 60e3
H_AIR = 8000.0


def single_species(beta_scattering=1e-5, beta_absorption=0.0, scale_height=H_AIR, phase_spec="rayleigh",
                   top=TOP, albedo=0.0, sun_value=1.0, extra_species=()):
    """A one-species exponential atmosphere with a flat unit solar spectrum."""
    species = [{"name": "air", "scattering": {"type": "constant", "value_per_m": beta_scattering},
                "absorption": {"type": "constant", "value_per_m": beta_absorption},
                "phase": phase_spec if isinstance(phase_spec, dict) else {"type": phase_spec},
                "density": [{"scale_height_m": scale_height}]}]
    species.extend(extra_species)
    return Atmosphere.from_dict({
        "name": "test", "planet_radius_m": R, "top_altitude_m": top, "ground_albedo": albedo,
        "sun": {"spectrum": {"type": "constant", "value": sun_value}, "angular_diameter_deg": 0.545},
        "species": species})


ZENITH = np.array([[0.0, 0.0, 1.0]])


def test_vertical_transmittance_matches_closed_form_exponential_profile():
    # τ = β·H·(e^{−h0/H} − e^{−Z/H}) for a vertical ray from altitude h0 (exact integral).
    beta = 2e-5
    atm = single_species(beta_scattering=beta)
    for h0 in (0.0, 3000.0, 20000.0):
        expected = math.exp(-beta * H_AIR * (math.exp(-h0 / H_AIR) - math.exp(-TOP / H_AIR)))
        got = sky.transmittance(atm, [550.0], h0, ZENITH)[0, 0]
        assert got == pytest.approx(expected, rel=1e-5)
        # second-order quadrature: 8× the steps, ~64× closer
        fine = sky.transmittance(atm, [550.0], h0, ZENITH, steps=2048)[0, 0]
        assert abs(fine - expected) < abs(got - expected) / 30 + 1e-15


def test_pure_absorber_tent_layer_gives_exp_minus_column():
    # Bruneton 2017's reference test: an ozone-like tent 10–25–40 km with peak coefficient
    # 0.3 / 15 km has vertical optical depth exactly 0.3 (the tent's integral is 15 km).
    ozone = {"name": "ozone", "scattering": {"type": "zero"},
             "absorption": {"type": "constant", "value_per_m": 0.3 / 15000.0}, "phase": {"type": "isotropic"},
             "density": [{"below_altitude_m": 25000.0, "linear_term_per_m": 1 / 15000.0, "constant_term": -2 / 3},
                         {"linear_term_per_m": -1 / 15000.0, "constant_term": 8 / 3}]}
    atm = single_species(beta_scattering=0.0, extra_species=[ozone])
    got = sky.transmittance(atm, [600.0], 0.0, ZENITH)[0, 0]
    assert got == pytest.approx(math.exp(-0.3), rel=1e-4)
    # and it scatters nothing: the sky is black
    radiance = sky.spectral_radiance(atm, [600.0], [[0.3, 0.0, 0.95]], [0.0, 0.0, 1.0], 0.0, backend="numpy")
    assert np.all(radiance == 0.0)


def test_rays_into_the_ground_transmit_nothing_and_rays_from_space_missing_transmit_all():
    atm = single_species()
    assert sky.transmittance(atm, [550.0], 0.0, [[1.0, 0.0, -0.01]])[0, 0] == 0.0
    assert sky.transmittance(atm, [550.0], 200e3, [[0.0, 0.0, 1.0]])[0, 0] == 1.0


def test_vertical_single_scattering_equals_E_P_tau_exp_minus_tau():
    # Sun and view at the zenith, extinction = scattering: the sun path from height h plus
    # the view path to h always sum to the total vertical τ, so L = E·P(1)·τ·e^{−τ}
    # exactly (Bruneton 2017 reference tests).
    beta = 1.2e-5
    atm = single_species(beta_scattering=beta)
    tau = beta * H_AIR * (1.0 - math.exp(-TOP / H_AIR))
    expected = 1.0 * phase.rayleigh(1.0) * tau * math.exp(-tau)
    got = sky.spectral_radiance(atm, [550.0], ZENITH, [0.0, 0.0, 1.0], 0.0, view_steps=256,
                                sun_transmittance="direct", sun_steps=256, backend="numpy")[0, 0]
    assert got == pytest.approx(expected, rel=2e-4)


def test_optically_thin_limit_matches_analytic_single_scattering():
    # τ → 0: L = E·P(cos γ)·β·∫ρ dt along the view ray; for a horizontal-ish slant ray we
    # compare with the same column integrated independently on a fine grid.
    beta = 1e-5
    atm = single_species(beta_scattering=beta).with_density_multipliers({"air": 1e-6})
    view = np.array([[math.cos(math.radians(30)), 0.0, math.sin(math.radians(30))]])
    sun_dir = sky.sun_direction(45.0, 90.0)
    got = sky.spectral_radiance(atm, [550.0], view, sun_dir, 0.0, view_steps=512, backend="numpy")[0, 0]
    t = np.linspace(0.0, 400e3, 400001)
    mu = view[0, 2]
    h = np.sqrt(R * R + 2 * R * mu * t + t * t) - R
    column = np.trapz(np.exp(-h / H_AIR) * (h <= TOP), t)
    expected = phase.rayleigh(float(view[0] @ sun_dir)) * beta * 1e-6 * column
    assert got == pytest.approx(expected, rel=1e-3)


def test_rayleigh_colour_ratio_is_lambda_minus_four_in_the_thin_limit():
    air = {"name": "air", "scattering": {"type": "rayleigh", "coefficient_per_m": 1e-5, "reference_nm": 550.0},
           "absorption": {"type": "zero"}, "phase": {"type": "rayleigh"}, "density": [{"scale_height_m": H_AIR}]}
    atm = Atmosphere.from_dict({"name": "t", "planet_radius_m": R, "top_altitude_m": TOP,
                                "sun": {"spectrum": {"type": "constant", "value": 1.0}},
                                "species": [air]}).with_density_multipliers({"air": 1e-7})
    radiance = sky.spectral_radiance(atm, [400.0, 700.0], [[0.5, 0.0, 0.866]], sky.sun_direction(60, 0), 0.0,
                                     backend="numpy")[0]
    assert radiance[0] / radiance[1] == pytest.approx((700.0 / 400.0) ** 4, rel=1e-5)


@pytest.mark.parametrize("spec", [{"type": "rayleigh"}, {"type": "isotropic"},
                                  {"type": "henyey_greenstein", "g": 0.9},
                                  {"type": "henyey_greenstein", "g": -0.5},
                                  {"type": "cornette_shanks", "g": 0.76},
                                  {"type": "tabulated", "angles_deg": [0, 10, 30, 90, 180],
                                   "values": [50, 20, 5, 1, 2]}])
def test_phase_functions_integrate_to_one_over_the_sphere(spec):
    function = phase.PhaseFunction.from_dict(spec)
    # 2π ∫_{-1}^{1} p(μ) dμ, Gauss–Legendre with 400 nodes per sub-interval near the peak.
    nodes, weights = np.polynomial.legendre.leggauss(400)
    total = 0.0
    for low, high in ((-1.0, 0.9), (0.9, 0.99), (0.99, 1.0)):
        mu = 0.5 * (high - low) * nodes + 0.5 * (high + low)
        total += 0.5 * (high - low) * np.sum(weights * function(mu))
    assert 2 * np.pi * total == pytest.approx(1.0, abs=2e-4)


def test_sky_is_symmetric_about_the_suns_vertical_plane():
    atm = atmosphere.load_preset("earth-clear")
    sun_dir = sky.sun_direction(20.0, 135.0)
    rng = np.random.default_rng(3)
    views = rng.normal(size=(40, 3))
    views[:, 2] = np.abs(views[:, 2])
    views /= np.linalg.norm(views, axis=1, keepdims=True)
    # mirror each view in the vertical plane containing the sun (normal n = z × s).
    normal = np.cross([0.0, 0.0, 1.0], sun_dir)
    normal /= np.linalg.norm(normal)
    mirrored = views - 2.0 * (views @ normal)[:, None] * normal
    wavelengths = np.linspace(360, 830, 8)
    a = sky.spectral_radiance(atm, wavelengths, views, sun_dir, 0.0, backend="numpy")
    b = sky.spectral_radiance(atm, wavelengths, mirrored, sun_dir, 0.0, backend="numpy")
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=0)


def test_single_scattering_converges_as_steps_grow():
    atm = atmosphere.load_preset("earth-clear")
    sun_dir = sky.sun_direction(10.0, 0.0)
    views = np.array([[0.0, 0.99, 0.141], [0.0, -0.8, 0.6], [0.0, 0.0, 1.0], [0.7, 0.0, 0.714]])
    wavelengths = [450.0, 550.0, 650.0]
    reference = sky.spectral_radiance(atm, wavelengths, views, sun_dir, 0.0, view_steps=1024, backend="numpy")
    errors = []
    for steps in (4, 8, 16, 32, 64):
        value = sky.spectral_radiance(atm, wavelengths, views, sun_dir, 0.0, view_steps=steps, backend="numpy")
        errors.append(np.max(np.abs(value / reference - 1.0)))
    assert all(b < a for a, b in zip(errors, errors[1:])), errors
    # second-order quadrature: doubling the steps cuts the error by ~4 once resolved
    assert errors[-1] < errors[-2] / 2.5 and errors[-1] < 2e-3, errors


def test_table_interpolation_error_is_below_one_percent():
    atm = atmosphere.load_preset("earth-clear")
    wavelengths = np.linspace(360, 830, 32)
    for elevation in (3.0, 35.0):
        sun_dir = sky.sun_direction(elevation, 200.0)
        bake = sky.bake_equirect(atm, sun_dir, 256, 128, backend="numpy")
        rows = np.arange(0, 64, 4)
        cols = np.arange(3, 256, 23)
        dirs = sky.equirect_directions(256, 128)[rows][:, cols].reshape(-1, 3)
        direct = sky.spectral_radiance(atm, wavelengths, dirs, sun_dir, 0.0, backend="numpy")
        from kernels import colour_space

        rgb = direct @ colour_space.spectral_to_rgb_matrix(wavelengths).T
        luminance = colour_space.luminance_weights()
        table = bake.image[rows][:, cols].reshape(-1, 3)
        error = np.abs(table @ luminance / (rgb @ luminance) - 1.0)
        assert error.max() < 0.01, (elevation, error.max())


def test_earths_shadow_darkens_the_antisolar_horizon_after_sunset():
    # Sun 1° below the horizon: the lowest antisolar sky lies in the planet's shadow
    # (single scattering gives exactly 0 there), while the sky toward the sun is lit.
    atm = atmosphere.load_preset("earth-clear")
    sun_dir = sky.sun_direction(-1.0, 90.0)
    toward = [math.cos(math.radians(0.5)), 0.0, math.sin(math.radians(0.5))]
    away = [-math.cos(math.radians(0.5)), 0.0, math.sin(math.radians(0.5))]
    radiance = sky.spectral_radiance(atm, [550.0], [toward, away], sun_dir, 0.0, backend="numpy")
    assert radiance[0, 0] > 0 and radiance[1, 0] == 0.0


def test_ground_reflects_the_direct_sun_lambertian():
    # Below the horizon at sea level the view ray has zero length: L = albedo/π·E·T_sun·μ_s.
    atm = single_species(albedo=0.4)
    sun_dir = sky.sun_direction(30.0, 0.0)
    got = sky.spectral_radiance(atm, [550.0], [[0.0, 0.6, -0.8]], sun_dir, 0.0, backend="numpy",
                                sun_transmittance="direct", sun_steps=512)[0, 0]
    sun_t = sky.transmittance(atm, [550.0], 0.0, sun_dir[None, :])[0, 0]
    assert got == pytest.approx(0.4 / math.pi * 1.0 * sun_t * math.sin(math.radians(30.0)), rel=1e-5)
