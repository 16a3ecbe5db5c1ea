"""Physics of the multiple-scattered sky, against the independent Monte Carlo reference
(tests/reference/monte_carlo.py) and against conservation laws.

Heavy convergence and accuracy sweeps are in bench/sky_ms.py (figures in docs/NUMERICS.md);
these cases are small but discriminating: each fails for a missing order, a wrong phase
normalisation, a dropped ground term or a broken shadow.
"""
import dataclasses
import functools

import numpy as np
import pytest

from kernels import atmosphere, colour_space, sky
from kernels.sky import ms_grid, multiple_scattering as ms, optical_depth
from kernels.sky.optics import build_optics
from tests.reference import monte_carlo

ACCURATE = ms.Settings("accurate")
# The accurate tables cost ~5 CPU s each whatever the number of wavelengths (the geometry of the
# marches dominates), so tests of the same atmosphere share one wavelength set and one table:
# the twilight test's and the Monte Carlo comparison's on earth-clear, the fast method's and the
# Monte Carlo comparison's on bruneton-2017-demo (ms_tables_dir keeps them whatever the order).
TWELVE = np.linspace(360.0, 830.0, 12)        # earth-clear (its albedo 0.3)
EIGHT = np.linspace(360.0, 830.0, 8)          # bruneton-2017-demo (its albedo 0.1)
# Smaller tables for the properties that hold at any resolution (monotone in albedo, orders
# decreasing): a quarter of the default's cost.
COARSE = ms.Settings("accurate", table_size=ms_grid.TableSize(10, 16, 13, 9, 6, 10))


@pytest.fixture(scope="module")
def ms_tables_dir(tmp_path_factory):
    """An on-disk cache of the multiple-scattering tables for this module only (the memory cache
    holds 4 entries, fewer than the module makes): computed here in this run, never reused from
    an earlier one, so every test still runs the kernel it checks."""
    return str(tmp_path_factory.mktemp("ms_tables"))


def _directions(pairs):
    return np.array([sky.sun_direction(elevation, azimuth) for elevation, azimuth in pairs])


def _luminance(radiance, wavelengths):
    return radiance @ colour_space.cmf_weights(wavelengths)[1]


def _within_noise(kernel, result, bias):
    """|kernel − MC| ≤ 3σ_MC + bias·MC elementwise (σ the MC's own standard error)."""
    return np.abs(kernel - result.radiance) <= 3.0 * result.standard_error + bias * result.radiance


@functools.lru_cache(maxsize=None)
def _conservative_atmosphere():
    """Rayleigh air and non-absorbing aerosol, no ozone, black ground: nothing absorbs but the ground."""
    data = atmosphere.load_preset("earth-clear").to_dict()
    data["ground_albedo"] = 0.0
    data["species"] = [s for s in data["species"] if s["name"] != "ozone"]
    for species in data["species"]:
        species["absorption"] = {"type": "zero"}
    return atmosphere.Atmosphere.from_dict(data)


def test_optically_thin_limit_is_single_scattering():
    wavelengths = np.array([450.0, 600.0])
    views = _directions([(60, 0), (8, 150), (25, 80)])
    sun = sky.sun_direction(35.0, 0.0)
    fractions = []
    for factor in (0.01, 0.1):
        model = atmosphere.load_preset("earth-clear").with_ground_albedo(0.0).with_density_multipliers(
            {"air": factor, "aerosol": factor})
        single = sky.spectral_radiance(model, wavelengths, views, sun, multiple_scattering="off")
        total = sky.spectral_radiance(model, wavelengths, views, sun, multiple_scattering=ACCURATE)
        fractions.append((total - single) / single)
        if factor == 0.01:
            # Few reference paths collide in so thin a sky, so its noise is a few per cent here.
            result = monte_carlo.radiance(model, wavelengths[:1], views[1:], sun, paths=30000, seed=11)
            assert np.all(_within_noise(single[1:, :1], result, 0.005))
            assert np.all(result.by_order[..., 1:].sum(axis=-1) < 0.03 * result.radiance)
    # Second order ∝ optical depth: 10× the air gives ≈ 10× the multiple-scattered fraction,
    # which vanishes with it (≤ 1.2 % at 1 % of Earth's air, where the horizon path is longest).
    assert np.all(fractions[0] > 0) and np.all(fractions[0] < 0.015)
    assert np.all((fractions[1] / fractions[0] > 7.0) & (fractions[1] / fractions[0] < 11.0))


def _hemisphere(count, low, high):
    """Gauss–Legendre μ nodes/weights on [low, high] × 16 azimuths on [0, π] (folded weights)."""
    x, w = np.polynomial.legendre.leggauss(count)
    mu = low + 0.5 * (high - low) * (x + 1.0)
    weights_mu = 0.5 * (high - low) * w
    phi = np.linspace(0.0, np.pi, 16)
    weights_phi = np.full(16, 2.0 * np.pi / 15)
    weights_phi[[0, -1]] = np.pi / 15
    m, p = np.meshgrid(mu, phi, indexing="ij")
    sin = np.sqrt(1.0 - m ** 2)
    dirs = np.stack([sin * np.cos(p), sin * np.sin(p), m], axis=-1).reshape(-1, 3)
    return dirs, (np.abs(m) * weights_mu[:, None] * weights_phi[None, :]).ravel()


def test_conservative_atmosphere_over_black_ground_conserves_energy():
    """Incident power π R_top² E = power leaving the top (sky + direct beam) + power absorbed by the ground."""
    model = _conservative_atmosphere()
    wavelengths = np.array([400.0, 550.0])
    planet, top = model.planet_radius_m, model.top_radius_m
    solar = model.sun.irradiance_w_m2_nm(wavelengths)
    limb = -np.sqrt(1.0 - (planet / top) ** 2)
    down = [_hemisphere(10, -1.0, limb), _hemisphere(10, limb, 0.0)]
    up_dirs, up_weights = _hemisphere(16, 0.0, 1.0)
    # The sun's cosine at a point of the sphere: Gauss nodes on pieces, dense at the terminator.
    nodes, node_weights = [], []
    for a, b, n in ((-1.0, -0.4, 4), (-0.4, -0.1, 8), (-0.1, 0.1, 10), (0.1, 1.0, 8)):
        x, w = np.polynomial.legendre.leggauss(n)
        nodes.append(a + 0.5 * (b - a) * (x + 1.0))
        node_weights.append(0.5 * (b - a) * w)
    up_flux = {"off": 0.0, "accurate": 0.0}
    ground_flux = {"off": 0.0, "accurate": 0.0}
    for mu_s, weight in zip(np.concatenate(nodes), np.concatenate(node_weights)):
        sun = np.array([np.sqrt(1.0 - mu_s ** 2), 0.0, mu_s])
        direct = solar * max(mu_s, 0.0) * sky.transmittance(model, wavelengths, 0.0, sun[None, :])[0]
        for name, settings in (("off", "off"), ("accurate", ACCURATE)):
            exits = sum(w @ sky.spectral_radiance(model, wavelengths, d, sun, top - planet,
                                                  multiple_scattering=settings) for d, w in down)
            sky_down = up_weights @ sky.spectral_radiance(model, wavelengths, up_dirs, sun, 0.0,
                                                          multiple_scattering=settings)
            up_flux[name] = up_flux[name] + weight * exits
            ground_flux[name] = ground_flux[name] + weight * (sky_down + direct)
    # The direct beam through the limb (impact parameter between R and R_top) leaves the top too.
    x, w = np.polynomial.legendre.leggauss(24)
    impact = planet + 0.5 * (top - planet) * (x + 1.0)
    chords = np.stack([np.zeros_like(impact), impact / top, -np.sqrt(1.0 - (impact / top) ** 2)], axis=-1)
    beam = (0.5 * (top - planet) * w * impact) @ sky.transmittance(model, wavelengths, top - planet, chords)
    incident = np.pi * top ** 2 * solar
    balance = {name: (2.0 * np.pi * (top ** 2 * up_flux[name] + planet ** 2 * ground_flux[name])
                      + 2.0 * np.pi * solar * beam) / incident for name in up_flux}
    assert np.all(np.abs(balance["accurate"] - 1.0) < 0.01), balance
    # Single scattering alone loses the light scattered more than once (measured 13 % at 400 nm).
    assert np.all(balance["off"] < 0.97), balance


def test_each_order_adds_less_than_the_one_before():
    wavelengths = np.linspace(360.0, 830.0, 5)
    for name in ("earth-clear", "bruneton-2017-demo", "earth-hazy"):
        optics = build_optics(atmosphere.load_preset(name), wavelengths)
        settings = dataclasses.replace(COARSE, max_order=7, tolerance=0.0)
        result = ms.tables(optics, settings, optical_depth.column_lut(optics))
        norms = np.vstack([result.ground_norms[:1], result.order_norms])   # E⁽¹⁾, C⁽²⁾, C⁽³⁾, … per wavelength
        assert np.all(np.diff(result.order_norms, axis=0) < 0), name
        assert np.all(np.diff(result.ground_norms, axis=0) < 0), name
        assert norms.shape[0] >= 6
    model = atmosphere.load_preset("earth-clear")
    mc = monte_carlo.radiance(model, np.array([450.0]), _directions([(20, 120)]), sky.sun_direction(30, 0),
                              paths=20000, seed=5)
    orders = mc.by_order[0, 0, :6]
    assert np.all(np.diff(orders) < 0)


def test_ground_albedo_raises_the_sky_monotonically():
    wavelengths = np.array([420.0, 550.0, 680.0])
    views = _directions([(85, 0), (30, 90), (5, 180), (1, 10), (-5, 200), (-40, 30)])
    sun = sky.sun_direction(20.0, 0.0)
    base = atmosphere.load_preset("earth-clear")
    radiances = np.array([sky.spectral_radiance(base.with_ground_albedo(a), wavelengths, views, sun,
                                                multiple_scattering=COARSE) for a in (0.0, 0.25, 0.5, 0.75, 1.0)])
    assert np.all(np.diff(radiances, axis=0) > 0)
    # The sky above the horizon brightens too: light the ground sends back up is scattered down.
    assert np.all(radiances[-1, :4] / radiances[0, :4] > 1.05)
    mc = [monte_carlo.radiance(base.with_ground_albedo(a), np.array([680.0]), views[:1], sun, paths=15000,
                               seed=9).radiance[0, 0] for a in (0.0, 1.0)]
    assert mc[1] / mc[0] > 1.5 and abs(radiances[-1, 0, 2] / radiances[0, 0, 2] / (mc[1] / mc[0]) - 1) < 0.1


def test_twilight_sky_is_finite_non_negative_and_darkens(ms_tables_dir):
    wavelengths = TWELVE
    views = _directions([(90, 0), (45, 0), (10, 0), (2, 0), (10, 180), (2, 180), (30, 90), (-3, 0)])
    model = atmosphere.load_preset("earth-clear")
    luminance, single = [], []
    for elevation in (-2.0, -6.0, -10.0):
        sun = sky.sun_direction(elevation, 0.0)
        radiance = sky.spectral_radiance(model, wavelengths, views, sun, multiple_scattering=ACCURATE,
                                         cache_dir=ms_tables_dir)
        assert np.all(np.isfinite(radiance)) and np.all(radiance >= 0)
        luminance.append(_luminance(radiance, wavelengths))
        single.append(_luminance(sky.spectral_radiance(model, wavelengths, views, sun, multiple_scattering="off"),
                                 wavelengths))
    luminance = np.array(luminance)
    assert np.all(luminance[:, :7] > 0) and np.all(np.diff(luminance, axis=0) < 0)
    # At −10° single scattering leaves the anti-solar sky nearly black; multiple scattering lights it.
    assert np.all(luminance[2, 4:6] > 3.0 * single[2][4:6])


@pytest.mark.parametrize("preset, albedo, sun_elevation, altitude, table_set, picked", [
    ("earth-clear", 0.3, 30.0, 1000.0, TWELVE, [2, 6]), ("bruneton-2017-demo", 0.1, 60.0, 0.0, EIGHT, [1, 4])])
def test_accurate_default_matches_monte_carlo(preset, albedo, sun_elevation, altitude, table_set, picked,
                                              ms_tables_dir):
    """At 445/616 nm and 427/629 nm: the kernel runs on the whole wavelength set of the twilight
    or the fast test, whose tables this shares, the reference at two of its wavelengths."""
    model = atmosphere.load_preset(preset).with_ground_albedo(albedo)
    wavelengths = table_set[picked]
    views = _directions([(80, 40), (15, 170), (3, 60)])
    sun = sky.sun_direction(sun_elevation, 0.0)
    kernel = sky.spectral_radiance(model, table_set, views, sun, altitude, multiple_scattering=ACCURATE,
                                   cache_dir=ms_tables_dir)[:, picked]
    single = sky.spectral_radiance(model, wavelengths, views, sun, altitude, multiple_scattering="off")
    result = monte_carlo.radiance(model, wavelengths, views, sun, altitude, paths=15000, seed=21)
    assert np.all(_within_noise(kernel, result, 0.02))
    assert not np.all(_within_noise(single, result, 0.02))      # the reference tells single scattering apart


def test_sun_on_the_horizon_matches_monte_carlo():
    """The sky of a sun at 0° and 1° just above the horizon, where the tables' sun coordinate
    must follow the terminator of every altitude (kernels.sky.ms_grid): tabulated in the sun's
    zenith angle instead, these views came out 8–25 % too bright (mean 13 % with the sun at 0°)
    against the reference."""
    model = atmosphere.load_preset("blender-multiple-scattering").with_ground_albedo(0.3)
    wavelengths = np.array([450.0, 550.0, 650.0])
    views = _directions([(1, 0), (1, 90), (1, 180)])
    ratios, noise = [], []
    for seed, elevation in enumerate((0.0, 1.0)):
        sun = sky.sun_direction(elevation, 0.0)
        kernel = sky.spectral_radiance(model, wavelengths, views, sun, multiple_scattering=ACCURATE)
        result = monte_carlo.radiance(model, wavelengths, views, sun, paths=2000, seed=31 + seed)
        assert np.all(_within_noise(kernel, result, 0.02))
        ratios.append(kernel / result.radiance)
        noise.append(result.standard_error / result.radiance)
    ratios, noise = np.array(ratios), np.array(noise)
    # The mean over 18 direction-wavelength pairs: its own noise is ~1.7 %.
    assert abs(ratios.mean() - 1.0) < 3.0 * np.sqrt((noise ** 2).sum()) / ratios.size + 0.01


def test_fast_method_is_within_its_measured_error(ms_tables_dir):
    """Hillaire 2020's isotropic LUT against the accurate tables (docs/NUMERICS.md has the sweep)."""
    wavelengths = EIGHT
    rng = np.random.default_rng(2)
    cos_zenith = rng.uniform(0.02, 1.0, 60)
    phi = rng.uniform(-np.pi, np.pi, 60)
    views = np.stack([np.sqrt(1 - cos_zenith ** 2) * np.cos(phi), np.sqrt(1 - cos_zenith ** 2) * np.sin(phi),
                      cos_zenith], axis=-1)
    model = atmosphere.load_preset("bruneton-2017-demo")
    sun = sky.sun_direction(45.0, 0.0)
    accurate = sky.spectral_radiance(model, wavelengths, views, sun, multiple_scattering=ACCURATE,
                                     cache_dir=ms_tables_dir)
    fast = sky.spectral_radiance(model, wavelengths, views, sun, multiple_scattering="fast")
    off = sky.spectral_radiance(model, wavelengths, views, sun, multiple_scattering="off")
    error = np.abs(fast / accurate - 1.0)
    assert np.median(error) < 0.05 and np.median(error) < 0.3 * np.median(np.abs(off / accurate - 1.0))
