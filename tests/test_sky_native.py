"""The C hot loops (kernels/_native/src/sky.c) agree with the NumPy reference to <= 1e-5."""
import numpy as np
import pytest

from kernels import atmosphere, sky
from kernels.sky import optical_depth

# Single scattering: these tests check the single-scattering march (see conftest.single_scattering).
pytestmark = pytest.mark.usefixtures("single_scattering")


def _relative_difference(a, b, floor):
    return np.max(np.abs(a - b) / np.maximum(np.abs(b), floor))


@pytest.mark.parametrize("preset, elevation, altitude", [
    ("earth-clear", 30.0, 0.0), ("earth-hazy", 1.5, 0.0), ("urban-smog", -4.0, 2000.0),
    ("bruneton-2017-demo", 12.0, 150e3), ("blender-single-scattering", 70.0, 30e3)])
def test_bake_agrees_between_c_and_numpy(preset, elevation, altitude):
    model = atmosphere.load_preset(preset)
    sun_dir = sky.sun_direction(elevation, 250.0)
    optical_depth.clear_lut_cache()
    reference = sky.bake_equirect(model, sun_dir, 128, 64, altitude_m=altitude, backend="numpy")
    optical_depth.clear_lut_cache()
    native = sky.bake_equirect(model, sun_dir, 128, 64, altitude_m=altitude, backend="c")
    assert native.parameters["backend"] == "c" and reference.parameters["backend"] == "numpy"
    floor = 1e-7 * float(reference.image.max())
    assert reference.image.max() > 0
    assert _relative_difference(native.image, reference.image, floor) <= 1e-5


def test_spectral_radiance_and_lut_agree_between_c_and_numpy():
    model = atmosphere.load_preset("earth-clear").with_ground_albedo(0.5)
    rng = np.random.default_rng(7)
    views = rng.normal(size=(64, 3))
    views /= np.linalg.norm(views, axis=1, keepdims=True)
    sun_dir = sky.sun_direction(8.0, 40.0)
    wavelengths = np.linspace(360, 830, 12)
    optical_depth.clear_lut_cache()
    a = sky.spectral_radiance(model, wavelengths, views, sun_dir, 100.0, backend="numpy")
    lut_numpy = next(iter(optical_depth._LUT_CACHE.values())).table
    optical_depth.clear_lut_cache()
    b = sky.spectral_radiance(model, wavelengths, views, sun_dir, 100.0, backend="c")
    lut_c = next(iter(optical_depth._LUT_CACHE.values())).table
    assert _relative_difference(lut_c, lut_numpy, 1e-12) <= 1e-9
    assert _relative_difference(b, a, 1e-9 * a.max()) <= 1e-5
    assert np.any(views[:, 2] < 0) and np.all(b >= 0)


def test_c_backend_rejects_inconsistent_arrays():
    from kernels import _native

    module = _native.require("sky")
    with pytest.raises(ValueError, match="layers"):
        module.column_lut(np.zeros((4, 4, 1)), np.zeros((1, 1, 4)), np.ones(1, np.int32), 1.0, 2.0, 4, 0, 1)


def test_skyaddon_native_0_forces_the_numpy_path(monkeypatch):
    monkeypatch.setenv("SKYADDON_NATIVE", "0")
    bake = sky.bake_equirect(atmosphere.load_preset("earth-clear"), sky.sun_direction(20, 0), 32, 16)
    assert bake.parameters["backend"] == "numpy"
    monkeypatch.setenv("SKYADDON_NATIVE", "1")
    assert sky.bake_equirect(atmosphere.load_preset("earth-clear"), sky.sun_direction(20, 0), 32, 16,
                             backend="auto").parameters["backend"] == "c"


def test_tabulated_phase_and_non_scattering_atmospheres_agree_between_c_and_numpy():
    from kernels.atmosphere import Atmosphere

    def make(species):
        return Atmosphere.from_dict({"planet_radius_m": 6360e3, "top_altitude_m": 60e3, "ground_albedo": 0.3,
                                     "sun": {"spectrum": {"type": "constant", "value": 1.0}}, "species": species})

    dust = {"name": "dust", "scattering": {"type": "constant", "value_per_m": 1e-5}, "absorption": {"type": "zero"},
            "phase": {"type": "tabulated", "angles_deg": [0, 30, 180], "values": [10, 2, 1]},
            "density": [{"scale_height_m": 2000.0}]}
    absorber = {"name": "ozone", "scattering": {"type": "zero"},
                "absorption": {"type": "constant", "value_per_m": 1e-5}, "phase": {"type": "isotropic"},
                "density": [{"scale_height_m": 8000.0}]}
    for model in (make([dust]), make([absorber])):
        sun_dir = sky.sun_direction(30.0, 0.0)
        a = sky.bake_equirect(model, sun_dir, 64, 32, backend="numpy").image
        b = sky.bake_equirect(model, sun_dir, 64, 32, backend="c").image
        assert _relative_difference(b, a, 1e-7 * a.max()) <= 1e-5
    assert np.all(a[:16] == 0.0) and a[16:].max() > 0  # absorber: black sky, sunlit ground below
