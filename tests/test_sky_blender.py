"""Side by side with Blender 5.0's own Sky Texture, rendered by Cycles, by elevation band.

Cycles renders a world holding only a Sky Texture (no sun disc) through an upper-hemisphere
equirectangular panorama (tests/blender_sky.py); every pixel is compared with ours in the
same direction.

* PREETHAM: the same closed form (Preetham 1999 with Perez 1993), so every pixel's
  chromaticity must agree to 1e-5 and the luminance differ only by the two unit
  conventions (Blender: 0.06 × kcd·m⁻²; ours: cd·m⁻²/683), in every elevation band.
* SINGLE_SCATTERING against the ``blender-single-scattering`` preset: the same published
  model and parameters, integrated with different numerics.  Blender's render is
  reproduced per pixel by a model of its numerics (tests/blender_numerics.py), so the
  cause of every difference is known; ours agrees with an independent converged
  integration of the model in every band, Blender's does not (it is darker near the
  horizon and around a high sun; docs/VS_BLENDER.md has the numbers and their causes).
  These renders also pin the sun-rotation convention: Blender's sun_rotation r puts the
  sun where our sun_direction(elevation, r) does (a wrong convention fails the per-pixel
  reproduction next to the sun).
"""
import math

import numpy as np
import pytest

import blender_numerics
from blender_sky import BANDS_DEG, band_statistics, rec709_xyz, render_blender_sky
from kernels import atmosphere, colour_space, sky
from kernels.preetham import Preetham

# Blender's Single Scattering against our single scattering: kernel calls without
# ``multiple_scattering`` get "off" (conftest.single_scattering).
pytestmark = [pytest.mark.blender, pytest.mark.render, pytest.mark.usefixtures("single_scattering")]

# Blender's Preetham luminance is 0.06 × Preetham's kcd·m⁻² (shader_nodes.cpp); ours is
# cd·m⁻² / 683 lm·W⁻¹ (kernels.colour_space), so Blender / ours = 0.06 × 683 / 1000.
BLENDER_PREETHAM_SCALE = 0.06 * 683.0 / 1000.0


@pytest.mark.parametrize("turbidity, elevation, azimuth", [(3.0, 30.0, 0.0), (2.0, 10.0, 120.0), (9.0, 5.0, 250.0)])
def test_preetham_matches_blenders_preetham_sky_in_every_band(turbidity, elevation, azimuth):
    sun = sky.sun_direction(elevation, azimuth)
    pixels, directions = render_blender_sky("PREETHAM", 72, 18, sun_direction=sun, turbidity=turbidity)
    model = Preetham(turbidity)
    ours = model.sky_xyz(directions.reshape(-1, 3), sun).reshape(pixels.shape)
    theirs = rec709_xyz(pixels)
    chromaticity = lambda xyz: xyz[..., :2] / xyz.sum(axis=-1, keepdims=True)
    # measured: 3e-7 (float32 texture arithmetic); before the colour fix 0.021 in xy, 0.064 in rgb
    assert np.abs(chromaticity(theirs) - chromaticity(ours)).max() < 1e-5
    rgb_ours = ours @ colour_space.xyz_to_rgb_matrix("Linear Rec.709").T
    rgb_chromaticity = lambda rgb: rgb / rgb.sum(axis=-1, keepdims=True)
    assert np.abs(rgb_chromaticity(pixels) - rgb_chromaticity(rgb_ours)).max() < 1e-5
    rows = band_statistics(theirs[..., 1], ours[..., 1], directions)
    assert len(rows) == len(BANDS_DEG) - 1  # every band but 0–2° has pixels at 18 rows
    for low, high, mean, lowest, highest, _ in rows:
        assert lowest == pytest.approx(BLENDER_PREETHAM_SCALE, rel=1e-4), (low, high)
        assert highest == pytest.approx(BLENDER_PREETHAM_SCALE, rel=1e-4), (low, high)


@pytest.mark.parametrize("working_space", ["Linear Rec.2020", "ACEScg"])
def test_preetham_rgb_matches_blenders_in_every_working_space(working_space):
    # Cycles converts XYZ (D65-referred) to the file's working space; so do we, Bradford-
    # adapting to ACEScg's white: every pixel's RGB must agree up to Blender's luminance scale.
    sun = sky.sun_direction(20.0, 60.0)
    pixels, directions = render_blender_sky("PREETHAM", 36, 9, sun_direction=sun, turbidity=4.0,
                                            working_space=working_space)
    ours = Preetham(4.0).sky_xyz(directions.reshape(-1, 3), sun).reshape(pixels.shape)
    rgb = ours @ colour_space.xyz_to_rgb_matrix(working_space).T
    np.testing.assert_allclose(pixels, BLENDER_PREETHAM_SCALE * rgb, rtol=2e-4)


# ---- Single Scattering --------------------------------------------------------------------

SUNS = [(0.0, 0.0), (3.0, 200.0), (10.0, 90.0), (30.0, 0.0), (60.0, 300.0), (90.0, 0.0)]
WIDTH, ROWS = 24, 90   # 15° columns, 1° rows: three rows in the 2–5° band


def _sun_frame(directions, sun):
    """Directions rotated about +Z so the sun lies in the x–z plane toward +x."""
    phi = math.atan2(sun[1], sun[0])
    c, s = math.cos(-phi), math.sin(-phi)
    d = directions.reshape(-1, 3)
    return np.stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1], d[:, 2]], axis=-1)


@pytest.fixture(scope="module")
def single_scattering_renders():
    return {(e, r): render_blender_sky("SINGLE_SCATTERING", WIDTH, ROWS, sun_elevation_deg=e, sun_rotation_deg=r,
                                       altitude=1.0, air_density=1.0, aerosol_density=1.0, ozone_density=1.0)
            for e, r in SUNS}


@pytest.mark.parametrize("elevation, rotation", SUNS)
def test_model_of_blenders_numerics_reproduces_its_single_scattering_render(single_scattering_renders, elevation,
                                                                            rotation):
    # 32 equal view steps attenuated to each step's far end, Gauss–Laguerre sun depth,
    # 21 wavelengths, the 512×256 texture, Cycles' bilinear lookup and its clamp of negative
    # Rec.709 components (the deep red low sky of a setting sun is out of gamut): measured
    # ≤ 1e-4 per pixel in luminance and chromaticity.
    pixels, directions = single_scattering_renders[(elevation, rotation)]
    sun = sky.sun_direction(elevation, rotation)
    model_xyz = blender_numerics.texture_xyz(_sun_frame(directions, sun), math.radians(elevation), 1.0,
                                             **blender_numerics.BLENDER).reshape(pixels.shape)
    model = rec709_xyz(np.maximum(model_xyz @ colour_space.xyz_to_rgb_matrix("Linear Rec.709").T, 0.0))
    theirs = rec709_xyz(pixels)
    ratio = theirs[..., 1] / model[..., 1]
    assert np.abs(ratio - 1.0).max() < 1e-3, (ratio.min(), ratio.max())
    xy = lambda xyz: xyz[..., :2] / xyz.sum(axis=-1, keepdims=True)
    assert np.abs(xy(theirs) - xy(model)).max() < 2e-4


# One direction per band centre and four azimuths from the sun: the independent converged
# integration is slow (1024 view steps × 64 sun steps per sample).
BAND_CENTRES_DEG = [0.5 * (low + high) for low, high in BANDS_DEG]
AZIMUTHS_FROM_SUN_DEG = (0.0, 45.0, 100.0, 180.0)


def _band_directions():
    elevation = np.radians(np.repeat(BAND_CENTRES_DEG, len(AZIMUTHS_FROM_SUN_DEG)))
    azimuth = np.radians(np.tile(AZIMUTHS_FROM_SUN_DEG, len(BAND_CENTRES_DEG)))
    return np.stack([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                     np.sin(elevation)], axis=-1)


@pytest.mark.parametrize("elevation", [e for e, _ in SUNS])
def test_preset_agrees_with_an_independent_converged_integration_in_every_band(elevation):
    # Our default quadrature (32 crowded view steps, the column LUT, 48 wavelengths with
    # hat-weighted CMFs) against blender_numerics' converged choices (own geometry and
    # quadrature, nothing from kernels.sky): measured ≤ 0.4 % in every band.
    directions = _band_directions()
    sun_frame_sun = np.array([math.cos(math.radians(elevation)), 0.0, math.sin(math.radians(elevation))])
    wavelengths = np.linspace(360, 830, 48)
    preset = atmosphere.load_preset("blender-single-scattering")
    ours = colour_space.spectral_to_xyz(
        sky.spectral_radiance(preset, wavelengths, directions, sun_frame_sun, 1.0), wavelengths)[:, 1]
    converged = blender_numerics.xyz(blender_numerics.spectra(directions, math.radians(elevation), 1.0,
                                                              **blender_numerics.CONVERGED))[:, 1]
    ratio = (ours / converged).reshape(len(BANDS_DEG), -1)
    assert np.abs(ratio - 1.0).max() < 5e-3, ratio


def test_the_independent_integration_is_converged():
    # Doubling the view and sun steps changes nothing by more than 2e-4: a 3° sun, toward
    # and away from it, at the horizon (the longest chords), at 3.5° and at 85°.
    directions = _band_directions().reshape(len(BANDS_DEG), len(AZIMUTHS_FROM_SUN_DEG), 3)[[0, 1, -1]][:, [0, 3]]
    directions = directions.reshape(-1, 3)
    coarse = blender_numerics.spectra(directions, math.radians(3.0), 1.0, **blender_numerics.CONVERGED)
    fine_choices = dict(blender_numerics.CONVERGED, view_steps=2 * blender_numerics.CONVERGED["view_steps"],
                        sun_steps=2 * blender_numerics.CONVERGED["sun_steps"])
    fine = blender_numerics.spectra(directions, math.radians(3.0), 1.0, **fine_choices)
    ratio = blender_numerics.xyz(coarse)[:, 1] / blender_numerics.xyz(fine)[:, 1]
    assert np.abs(ratio - 1.0).max() < 2e-4, ratio


@pytest.mark.parametrize("elevation, rotation", SUNS)
def test_blenders_single_scattering_is_darker_where_its_quadrature_is_coarse(single_scattering_renders,
                                                                             elevation, rotation):
    # The documented gaps (docs/VS_BLENDER.md, README, the preset): Blender / ours per band,
    # ours being the converged sky (previous tests).  Low sky: its 32 equal steps of 15–27 km
    # on the long chords, attenuated to each step's far end; near a high sun: the 1.9 km steps
    # against the 1.2 km aerosol layer plus its texture's blur of the forward peak.
    pixels, directions = single_scattering_renders[(elevation, rotation)]
    sun = sky.sun_direction(elevation, rotation)
    wavelengths = np.linspace(360, 830, 48)
    preset = atmosphere.load_preset("blender-single-scattering")
    ours = colour_space.spectral_to_xyz(
        sky.spectral_radiance(preset, wavelengths, directions.reshape(-1, 3), sun, 1.0), wavelengths)[:, 1]
    rows = {(low, high): mean for low, high, mean, *_ in
            band_statistics(rec709_xyz(pixels)[..., 1], ours.reshape(pixels.shape[:2]), directions)}
    # measured (suns 0–90°): 0.72–0.80, 0.85–0.91, and ≥ 0.88 above 5°
    assert 0.70 < rows[(0.0, 2.0)] < 0.80
    assert 0.83 < rows[(2.0, 5.0)] < 0.92
    assert all(0.86 < mean < 1.01 for band, mean in rows.items() if band[0] >= 5.0), rows
