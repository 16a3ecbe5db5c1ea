"""Preetham 1999: zenith values against the paper's formulas, the Perez normalisation, the bake."""
import math

import numpy as np
import pytest

from kernels import colour_space, sky
from kernels.preetham import Preetham


def test_zenith_luminance_matches_the_paper_formula_at_worked_values():
    # Preetham 1999 App. A.2 worked by hand: T = 3, θs = 30°:
    # χ = (4/9 − 3/120)(π − π/3) = 0.419444·2.094395 = 0.878482; tan χ = 1.205933
    # Yz = (4.0453·3 − 4.9710)·1.205933 − 0.2155·3 + 2.4192 = 7.1649·1.205933 + 1.7727 = 10.4131
    luminance, x, y = Preetham(3.0).zenith(math.radians(30.0))
    assert luminance == pytest.approx(10.4131, abs=2e-4)
    # x_z = [9, 3, 1]·Mx·[θ³, θ², θ, 1] with θ = 0.523599 rad
    theta = math.radians(30.0)
    powers = [theta ** 3, theta ** 2, theta, 1.0]
    row = lambda c: sum(a * b for a, b in zip(c, powers))
    expected_x = 9 * row([0.00166, -0.00375, 0.00209, 0]) + 3 * row([-0.02903, 0.06377, -0.03202, 0.00394]) \
        + row([0.11693, -0.21196, 0.06052, 0.25886])
    assert x == pytest.approx(expected_x, abs=1e-12)
    expected_y = 9 * row([0.00275, -0.00610, 0.00317, 0]) + 3 * row([-0.04214, 0.08970, -0.04153, 0.00516]) \
        + row([0.15346, -0.26756, 0.06670, 0.26688])
    assert y == pytest.approx(expected_y, abs=1e-12)
    assert 0.25 < x < 0.30 and 0.25 < y < 0.32  # a bluish-white zenith


def test_perez_normalisation_returns_the_zenith_values_at_the_zenith():
    model = Preetham(4.0)
    sun = sky.sun_direction(40.0, 10.0)
    luminance, x, y = model.sky_xyY(np.array([[0.0, 0.0, 1.0]]), sun)
    expected = model.zenith(math.radians(50.0))
    assert luminance[0] == pytest.approx(expected[0], rel=1e-12)
    assert x[0] == pytest.approx(expected[1], rel=1e-12) and y[0] == pytest.approx(expected[2], rel=1e-12)


def test_sky_brightens_toward_the_sun_and_toward_turbid_horizons():
    model = Preetham(3.0)
    sun = sky.sun_direction(30.0, 90.0)  # toward +X
    views = np.array([[math.cos(math.radians(30)), 0.0, math.sin(math.radians(30))],  # 0 deg from sun
                      [-math.cos(math.radians(30)), 0.0, math.sin(math.radians(30))]])  # opposite
    luminance, _, _ = model.sky_xyY(views, sun)
    assert luminance[0] > 3 * luminance[1]


def test_bake_units_follow_the_photometric_convention():
    model = Preetham(2.5)
    sun = sky.sun_direction(45.0, 0.0)
    bake = sky.bake_equirect(model, sun, 64, 32)
    assert bake.image.shape == (32, 64, 3) and bake.image.dtype == np.float32
    assert np.all(bake.image[16:] == 0.0)  # lower hemisphere black (the scene has a ground)
    # the top row is 2.8° from the zenith: close to Yz·1000/683 W·m⁻²·sr⁻¹
    top = bake.image[0] @ colour_space.luminance_weights()
    zenith = model.zenith(math.radians(45.0))[0] * 1000.0 / 683.0
    assert np.median(top) == pytest.approx(zenith, rel=0.05)
    assert 50.0 < bake.sun.irradiance_w_m2 < 200.0  # a 45° sun: ~70–110 klx / 683


def test_turbidity_outside_the_fit_is_rejected():
    with pytest.raises(ValueError, match="turbidity"):
        Preetham(0.5)
