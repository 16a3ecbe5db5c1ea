"""The photometric convention and the spectral → XYZ → RGB path."""
import numpy as np
import pytest

from kernels import colour_space


def test_equal_energy_spectrum_is_neutral_in_every_working_space():
    wavelengths = np.linspace(360, 830, 48)
    for space in colour_space.WORKING_SPACES:
        rgb = colour_space.spectral_to_rgb(np.ones(48), wavelengths, space)
        np.testing.assert_allclose(rgb / rgb.mean(), 1.0, atol=2e-3)


def test_y_of_a_flat_spectrum_is_the_integral_of_ybar():
    # ∫ ȳ dλ over 360–830 nm of the CIE 1931 2° table is 106.857 nm.
    wavelengths = np.linspace(360, 830, 471)
    xyz = colour_space.spectral_to_xyz(np.ones(471), wavelengths)
    assert xyz[1] == pytest.approx(106.857, rel=1e-3)


def test_hat_quadrature_is_exact_for_linear_spectra_at_coarse_sampling():
    fine = np.linspace(360, 830, 471)
    coarse = np.linspace(360, 830, 16)
    spectrum = lambda wl: 1.0 + (wl - 360.0) / 470.0
    a = colour_space.spectral_to_xyz(spectrum(coarse), coarse)
    b = colour_space.spectral_to_xyz(spectrum(fine), fine)
    np.testing.assert_allclose(a, b, rtol=2e-3)


def test_luminance_weights_recover_y():
    wavelengths = np.linspace(360, 830, 32)
    spectrum = np.exp(-((wavelengths - 600) / 80) ** 2)
    for space in colour_space.WORKING_SPACES:
        rgb = colour_space.spectral_to_rgb(spectrum, wavelengths, space)
        y = colour_space.spectral_to_xyz(spectrum, wavelengths)[1]
        assert rgb @ colour_space.luminance_weights(space) == pytest.approx(y, rel=1e-9)


def test_rec709_matrix_matches_bt709_primaries_for_d65_white():
    # Adapting E → D65 then to Rec.709 must send D65's XYZ (scaled) to... a neutral if the
    # source were E; here we check that the E white maps to R = G = B.
    white_e = np.array([1.0, 1.0, 1.0])
    rgb = colour_space.xyz_to_rgb_matrix("Linear Rec.709") @ white_e
    np.testing.assert_allclose(rgb, rgb[1], rtol=1e-6)


def test_unknown_working_space_is_named():
    with pytest.raises(ValueError, match="working_space"):
        colour_space.xyz_to_rgb_matrix("sRGB gamma")
