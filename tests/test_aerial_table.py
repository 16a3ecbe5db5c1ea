"""The camera's aerial-perspective table: exact at its nodes, its measured interpolation error,
monotone in distance (kernels.sky.aerial_table)."""
import math

import numpy as np
import pytest

from kernels import atmosphere, colour_space, sky, spectra
from kernels.sky import aerial, aerial_table

# The segment integral against single-scattering references and closed forms: kernel calls
# without ``multiple_scattering`` get "off" (conftest.single_scattering); the tests that add the
# sky's multiple scattering name it.
pytestmark = pytest.mark.usefixtures("single_scattering")

WAVELENGTHS = spectra.default_wavelengths_nm(16)
EARTH = atmosphere.load_preset("earth-clear").with_density_multipliers({"aerosol": 1.5})
CAMERA = np.array([0.0, 0.0, 30.0])
FAR = 35000.0


@pytest.fixture(scope="module", params=[3.0, 30.0], ids=["sun 3 deg", "sun 30 deg"])
def case(request):
    sun = sky.sun_direction(request.param, 258.0)
    return sun, aerial_table.camera_table(EARTH, WAVELENGTHS, CAMERA[2], sun, FAR)


def test_lookup_reproduces_the_table_at_its_nodes(case):
    sun, table = case
    nodes = table.node_directions()[::7, ::5].reshape(-1, 3)
    transmittance, radiance = table.lookup(nodes, table.distances_m)
    exact = aerial.aerial_perspective(EARTH, WAVELENGTHS, CAMERA, nodes, table.distances_m, sun,
                                      steps=table.shape[2] * aerial_table.DEFAULT_STEPS_PER_SHELL)
    np.testing.assert_allclose(transmittance, exact.transmittance_rgb, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(radiance, exact.inscattered_rgb, rtol=1e-9, atol=1e-12)


def test_interpolation_error_is_about_one_percent_of_the_composite(case):
    """Random views from 0.5° below to 60° above the horizon, objects up to 4 km high and
    35 km away, as bright as 0.1× and 1× the far horizon haze: |Δ(T·L + L_in)| per channel
    over the composite's luminance.  Measured 0.6–1.0 % at the defaults (docs/NUMERICS.md)."""
    sun, table = case
    rng = np.random.default_rng(5)
    azimuth = rng.uniform(0.0, 2 * np.pi, 240)
    elevation = np.radians(np.concatenate([rng.uniform(-0.5, 4.0, 120), rng.uniform(-0.5, 60.0, 120)]))
    views = np.stack([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                      np.sin(elevation)], axis=1)
    distances = np.array([150.0, 600.0, 1500.0, 4000.0, 9000.0, 16000.0, 25000.0, 35000.0])
    height = CAMERA[2] + distances[None, :] * np.sin(elevation)[:, None]
    ground = np.where(elevation < 0, CAMERA[2] / np.maximum(-np.sin(elevation), 1e-12), np.inf)
    valid = (height < 4000.0) & (distances[None, :] < ground[:, None])
    exact = aerial.aerial_perspective(EARTH, WAVELENGTHS, CAMERA, views, distances, sun)
    transmittance, radiance = table.lookup(views, distances)
    luminance = colour_space.luminance_weights()
    for scale in (0.1, 1.0):
        card = scale * exact.inscattered_rgb[:, -1].mean()
        reference = exact.transmittance_rgb * card + exact.inscattered_rgb
        error = np.abs(transmittance * card + radiance - reference).max(axis=-1) / (reference @ luminance)
        assert error[valid].max() < 0.015


def test_lookup_is_monotone_in_distance_and_zero_at_the_camera(case):
    """T falls in every channel; the in-scatter's luminance grows (an RGB channel of a growing
    spectrum may fall: the working space's matrix has negative lobes)."""
    _, table = case
    rng = np.random.default_rng(2)
    views = rng.normal(size=(60, 3))
    distances = np.concatenate([[0.0], np.sort(rng.uniform(0.0, 1.2 * FAR, 80))])
    transmittance, radiance = table.lookup(views, distances)
    assert np.all(transmittance[:, 0] == 1.0) and np.all(radiance[:, 0] == 0.0)
    assert np.all(np.diff(transmittance, axis=1) <= 1e-15)
    luminance = radiance @ colour_space.luminance_weights()
    assert np.all(np.diff(luminance, axis=1) >= -1e-12 * luminance.max())
    # Beyond the last node the values stay at D's.
    far_t, far_l = table.lookup(views, [FAR, 2 * FAR, np.inf])
    np.testing.assert_array_equal(far_t[:, 1:], far_t[:, :1].repeat(2, 1))
    np.testing.assert_array_equal(far_l[:, 1:], far_l[:, :1].repeat(2, 1))


def test_shell_coefficients_integrate_back_to_the_nodes(case):
    """σ_k and ε_k of each shell, integrated as homogeneous slabs, give the next node."""
    _, table = case
    sigma, emission = table.shell_coefficients()
    lengths = np.diff(table.distances_m)[None, None, :, None]
    front = table.transmittance_rgb[:, :, :-1]
    np.testing.assert_allclose(front * np.exp(-sigma * lengths), table.transmittance_rgb[:, :, 1:],
                               rtol=1e-9, atol=1e-15)
    slab = aerial_table.slab_factor(sigma, lengths)[..., None, :]
    rebuilt = table.parts_rgb[:, :, :-1] + front[..., None, :] * emission * slab
    np.testing.assert_allclose(rebuilt, table.parts_rgb[:, :, 1:], rtol=1e-8, atol=1e-12)


@pytest.mark.parametrize("kwargs, message", [
    ({"max_distance_m": 0.0}, "max_distance_m: must be finite and > 0"),
    ({"max_distance_m": math.nan}, "max_distance_m: must be finite and > 0"),
    ({"rows": 1}, "rows: must be an integer >= 2"),
    ({"shells": 2.5}, "shells: must be an integer >= 1"),
    ({"distance_exponent": 0.5}, "distance_exponent: must lie in [1, 4]"),
    ({"camera_altitude_m": -1.0}, "altitude_m"),
])
def test_bad_table_arguments_are_refused_naming_them(kwargs, message):
    arguments = {"camera_altitude_m": 30.0, "max_distance_m": 1000.0}
    arguments.update(kwargs)
    altitude = arguments.pop("camera_altitude_m")
    far = arguments.pop("max_distance_m")
    with pytest.raises(ValueError) as caught:
        aerial_table.camera_table(EARTH, WAVELENGTHS, altitude, sky.sun_direction(10, 0), far, **arguments)
    assert str(caught.value).startswith(message)


def _slice_lookup(table, azimuth_rad, views, distances, samples=128):
    """What a cloud's material computes (skyaddon.aerial.nodes.haze_along) from the table's
    slice along ``azimuth_rad``: −ln T and the phase-free parts bilinear on the image grid of
    latitude rows (uniform in v) × ``samples`` distances uniform in (d/D)^(1/p), each species
    times its exact phase at the point's own direction."""
    transmittance, parts = table.slice(azimuth_rad, samples)
    rows = transmittance.shape[0]
    y = aerial_table.v_of(np.arcsin(np.clip(views[:, 2], -1.0, 1.0))) * (rows - 1)
    exponent = math.log(table.distances_m[1] / table.distances_m[-1]) / math.log(1.0 / table.shape[2])
    x = np.minimum(np.asarray(distances) / table.max_distance_m, 1.0) ** (1.0 / exponent) * (samples - 1)
    i = np.clip(np.floor(y).astype(int), 0, rows - 2)[:, None]
    j = np.clip(np.floor(x).astype(int), 0, samples - 2)[None, :]
    fy, fx = (y[:, None] - i), (x[None, :] - j)

    def image(array):
        extra = (None,) * (array.ndim - 2)
        weight = lambda w: w[(...,) + extra]
        return (array[i, j] * weight((1 - fy) * (1 - fx)) + array[i, j + 1] * weight((1 - fy) * fx)
                + array[i + 1, j] * weight(fy * (1 - fx)) + array[i + 1, j + 1] * weight(fy * fx))

    depth = image(-np.log(np.maximum(transmittance, 1e-30)))
    part = image(parts)
    cos_gamma = np.clip(views @ table.sun_dir, -1.0, 1.0)
    radiance = part[:, :, len(table.phases):].sum(axis=2)
    for s, phase in enumerate(table.phases):
        radiance = radiance + phase(cos_gamma)[:, None, None] * part[:, :, s]
    return np.exp(-depth), radiance


def test_a_clouds_slice_of_the_table_is_within_two_percent_of_the_exact_integral(case):
    """A cloud's material reads the table along the azimuth of the cloud's centre: points of
    the cloud up to 5° of azimuth away (the default scene's clouds span ±3.3–4.4°), 0–15° up, 1–35 km
    away, as bright as 0.1× and 1× the far horizon haze: |Δ(T·L + L_in)| per channel over the
    composite's luminance against the kernel's exact integral.  Measured 1.1 % at a 3° sun
    and 0.2 % at 30° (docs/NUMERICS.md); on the slice's own azimuth the distance resampling
    adds at most 0.15 % to the table's own error."""
    sun, table = case
    rng = np.random.default_rng(9)
    luminance = colour_space.luminance_weights()
    distances = np.array([1000.0, 3000.0, 8000.0, 15000.0, 25000.0, 35000.0])
    far = aerial.aerial_perspective(EARTH, WAVELENGTHS, CAMERA, [[1.0, 0.0, 0.0]], [np.inf], sun).inscattered_rgb
    worst = 0.0
    for centre in np.radians([0.0, 78.0, 168.0, 258.0, 300.0]):
        azimuth = centre + np.radians(rng.uniform(-5.0, 5.0, 24))
        elevation = np.radians(rng.uniform(0.0, 15.0, 24))
        views = np.stack([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                          np.sin(elevation)], axis=1)
        valid = CAMERA[2] + distances[None, :] * np.sin(elevation)[:, None] < 4000.0
        exact = aerial.aerial_perspective(EARTH, WAVELENGTHS, CAMERA, views, distances, sun)
        transmittance, radiance = _slice_lookup(table, centre, views, distances)
        for scale in (0.1, 1.0):
            card = scale * far[0, 0]
            reference = exact.transmittance_rgb * card + exact.inscattered_rgb
            error = np.abs(transmittance * card + radiance - reference).max(axis=-1) / (reference @ luminance)
            worst = max(worst, error[valid].max())
    assert worst < 0.02, worst
    # The same arithmetic on the slice's own azimuth is the table's lookup, resampled in distance.
    views = np.array([[math.cos(e) * math.cos(1.0), math.cos(e) * math.sin(1.0), math.sin(e)]
                      for e in np.radians([0.0, 0.7, 3.0, 12.0, 40.0])])
    slice_t, slice_l = _slice_lookup(table, 1.0, views, distances)
    table_t, table_l = table.lookup(views, distances)
    reference = table_t * 0.1 * far[0, 0] + table_l
    error = np.abs(slice_t * 0.1 * far[0, 0] + slice_l - reference).max(axis=-1) / (reference @ luminance)
    assert error.max() < 0.003, error.max()


@pytest.mark.parametrize("distances, message", [
    ([100.0, -1.0], "distances_m: must be >= 0 metres, got -1"),
    ([np.nan], "distances_m: must not be NaN"),
])
def test_a_lookup_refuses_a_negative_or_nan_distance_naming_it(case, distances, message):
    _, table = case
    with pytest.raises(ValueError) as caught:
        table.lookup([[1.0, 0.0, 0.0]], distances)
    assert str(caught.value) == message
    with pytest.raises(ValueError) as caught:
        table.lookup_parts([[1.0, 0.0, 0.0]], distances)
    assert str(caught.value) == message


@pytest.mark.parametrize("sun_elevation", [3.0, 30.0])
def test_with_multiple_scattering_the_table_is_within_one_and_a_half_percent(sun_elevation):
    """The sky's multiple scattering in the air ("accurate", as the quality levels use it): its
    source bends at its own azimuth nodes (uniform on [0, π]), which the table's default
    columns include.  Same views and measure as above; measured 0.43 % at a 3° sun with 25
    columns against 4.9 % with 24."""
    from kernels.sky import ms_grid
    assert (aerial_table.DEFAULT_COLUMNS - 1) % (ms_grid.TableSize().azimuth - 1) == 0
    sun = sky.sun_direction(sun_elevation, 258.0)
    table = aerial_table.camera_table(EARTH, WAVELENGTHS, CAMERA[2], sun, FAR, multiple_scattering="accurate")
    rng = np.random.default_rng(5)
    azimuth = rng.uniform(0.0, 2 * np.pi, 240)
    elevation = np.radians(np.concatenate([rng.uniform(-0.5, 4.0, 120), rng.uniform(-0.5, 60.0, 120)]))
    views = np.stack([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                      np.sin(elevation)], axis=1)
    distances = np.array([150.0, 600.0, 1500.0, 4000.0, 9000.0, 16000.0, 25000.0, 35000.0])
    height = CAMERA[2] + distances[None, :] * np.sin(elevation)[:, None]
    ground = np.where(elevation < 0, CAMERA[2] / np.maximum(-np.sin(elevation), 1e-12), np.inf)
    valid = (height < 4000.0) & (distances[None, :] < ground[:, None])
    exact = aerial.aerial_perspective(EARTH, WAVELENGTHS, CAMERA, views, distances, sun,
                                      multiple_scattering="accurate")
    transmittance, radiance = table.lookup(views, distances)
    luminance = colour_space.luminance_weights()
    for scale in (0.1, 1.0):
        card = scale * exact.inscattered_rgb[:, -1].mean()
        reference = exact.transmittance_rgb * card + exact.inscattered_rgb
        error = np.abs(transmittance * card + radiance - reference).max(axis=-1) / (reference @ luminance)
        assert error[valid].max() < 0.015, error[valid].max()
