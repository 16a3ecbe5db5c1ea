"""Bake a sky into a Blender equirectangular world texture plus the matching sun lamp.

The image holds the sky only, **without the sun disc**: in the scene the sun is a Cycles
sun lamp (``SkyBake.sun``), whose Strength is the sun's irradiance and whose Angle is its
angular diameter.  Putting the disc in the HDR as well would light the scene twice with
the sun (once from the world's importance-sampled hot spot, once from the lamp), and a
half-degree disc in a texture is badly sampled anyway.

Units (the photometric convention of :mod:`kernels.colour_space`): pixels are CIE-weighted
radiance, Y in W·m⁻²·sr⁻¹ (luminance / 683 lm·W⁻¹), in the chosen scene-linear working
space; the sun's ``irradiance_w_m2`` is its Y in W·m⁻² (illuminance / 683) and
``color_rgb`` = RGB / Y, so Strength × Color is the sun's RGB irradiance in the same units
as the HDR (negative components of an out-of-gamut, deep red low sun are clipped to 0,
like Blender's sky does).  Both come from the same spectra, so sky and sun stay in physical proportion.

Pixel mapping: Blender's Environment Texture equirectangular mapping, row 0 = zenith row
(see :mod:`kernels.sky.geometry`).
"""
import dataclasses
import time

import numpy as np

from .. import colour_space, spectra
from ..atmosphere import Atmosphere
from . import geometry, native, optical_depth, single_scattering, table
from .optics import build_optics
from .radiance import check_altitude, transmittance

DEFAULT_WAVELENGTH_COUNT = 32
DEFAULT_MEMORY_LIMIT_BYTES = 4 << 30


class SkyBakeTooLarge(MemoryError):
    """The requested bake would need more memory than allowed (the message gives the bytes)."""


@dataclasses.dataclass
class SunLamp:
    """What a Cycles sun lamp needs to stand for the sun of a baked sky."""

    direction: np.ndarray            # (3,) unit vector toward the sun, +Z up
    irradiance_w_m2: float           # Y irradiance at the observer (Cycles sun Strength)
    color_rgb: tuple                 # RGB / Y in the bake's working space
    angular_diameter_rad: float      # Cycles sun Angle
    spectral_irradiance_w_m2_nm: np.ndarray = None  # (W,) at the observer
    wavelengths_nm: np.ndarray = None

    def to_dict(self):
        elevation, azimuth = geometry.sun_angles_deg(self.direction)
        return {"direction": [float(v) for v in self.direction], "elevation_deg": elevation,
                "azimuth_deg": azimuth, "irradiance_w_m2": float(self.irradiance_w_m2),
                "color_rgb": [float(v) for v in self.color_rgb],
                "angular_diameter_rad": float(self.angular_diameter_rad)}


@dataclasses.dataclass
class SkyBake:
    image: np.ndarray                # (H, W, 3) float32, row 0 = zenith row
    sun: SunLamp
    working_space: str
    parameters: dict
    mean_luminance_cd_m2: float      # solid-angle mean over the upper hemisphere, cd·m⁻²
    sky_irradiance_w_m2: float       # Y irradiance of the sky on a horizontal plane, W·m⁻²
    seconds: float

    def to_dict(self):
        """JSON-serialisable summary (everything but the image)."""
        return {"sun": self.sun.to_dict(), "working_space": self.working_space,
                "parameters": self.parameters, "mean_luminance_cd_m2": self.mean_luminance_cd_m2,
                "sky_irradiance_w_m2": self.sky_irradiance_w_m2, "seconds": self.seconds,
                "width": int(self.image.shape[1]), "height": int(self.image.shape[0])}


def sun_lamp_from_spectrum(direction, spectral_irradiance, wavelengths_nm, angular_diameter_rad,
                           working_space, fallback_spectrum=None):
    """SunLamp from the sun's spectral irradiance at the observer (W·m⁻²·nm⁻¹)."""
    weights = colour_space.cmf_weights(wavelengths_nm)
    rgb_matrix = colour_space.spectral_to_rgb_matrix(wavelengths_nm, working_space)
    luminance = float(weights[1] @ spectral_irradiance)
    if luminance > 0:
        colour = rgb_matrix @ spectral_irradiance / luminance
    else:
        # Sun hidden: strength 0; the colour is that of the unattenuated sun so the lamp
        # still has a defined (irrelevant) colour.
        reference = fallback_spectrum if fallback_spectrum is not None else np.ones_like(spectral_irradiance)
        colour = rgb_matrix @ reference / max(float(weights[1] @ reference), 1e-300)
    # A deep-red setting sun lies outside narrow gamuts (Rec.709 blue < 0); a light cannot
    # have negative colour, so clip to 0 as Blender does for its sky texture.
    colour = np.maximum(colour, 0.0)
    return SunLamp(np.asarray(direction, dtype=np.float64), luminance, tuple(float(c) for c in colour),
                   float(angular_diameter_rad), np.asarray(spectral_irradiance), np.asarray(wavelengths_nm))


def atmosphere_sun(atmosphere, sun_dir, altitude_m, wavelengths_nm, working_space, steps=256):
    """The sun seen through the atmosphere: TOA spectrum × transmittance (0 below the horizon)."""
    wavelengths = spectra.check_wavelengths_nm(wavelengths_nm)
    top_of_atmosphere = atmosphere.sun.irradiance_w_m2_nm(wavelengths)
    sun_t = transmittance(atmosphere, wavelengths, altitude_m, sun_dir[None, :], steps=steps)[0]
    return sun_lamp_from_spectrum(sun_dir, top_of_atmosphere * sun_t, wavelengths,
                                  atmosphere.sun.angular_diameter_rad, working_space,
                                  fallback_spectrum=top_of_atmosphere)


def image_statistics(image, working_space):
    """(mean luminance cd·m⁻² over the upper hemisphere, horizontal sky irradiance Y W·m⁻²)."""
    height, width = image.shape[:2]
    luminance = (image @ colour_space.luminance_weights(working_space).astype(np.float32)).astype(np.float64)
    theta = geometry.equirect_zenith_angles(height)
    solid_angle = np.sin(theta) * (np.pi / height) * (2.0 * np.pi / width)  # per pixel, sr
    upper = theta < np.pi / 2
    row_sum = luminance.sum(axis=1)
    mean = float((row_sum[upper] * solid_angle[upper]).sum() / max(solid_angle[upper].sum() * width, 1e-300))
    irradiance = float((row_sum[upper] * solid_angle[upper] * np.cos(theta[upper])).sum())
    return mean * colour_space.LUMINOUS_EFFICACY_LM_W, irradiance


def _check_size(width, height, memory_limit_bytes, planes):
    for name, value in (("width", width), ("height", height)):
        if int(value) != value or int(value) < 2:
            raise ValueError(f"{name} must be an integer >= 2, got {value}")
    needed = int(width) * int(height) * 3 * 4 * (planes + 2)
    if needed > memory_limit_bytes:
        raise SkyBakeTooLarge(
            f"a {width}×{height} sky bake needs about {needed} bytes of memory, more than the "
            f"limit of {memory_limit_bytes} bytes")
    return int(width), int(height)


def bake_equirect(model, sun_dir, width, height, *, altitude_m=0.0, wavelengths=None, view_steps=None,
                  working_space="Linear Rec.709", progress=None, backend="auto",
                  table_zenith=None, table_azimuth=None,
                  lut_size=optical_depth.DEFAULT_LUT_SIZE,
                  lut_steps=optical_depth.DEFAULT_LUT_STEPS,
                  memory_limit_bytes=DEFAULT_MEMORY_LIMIT_BYTES):
    """Bake ``model`` (an Atmosphere or a kernels.preetham.Preetham) into an equirect SkyBake.

    ``sun_dir``: unit vector toward the sun (+Z up; see :func:`kernels.sky.sun_direction`).
    ``wavelengths``: nm samples (default 32 over 360–830 nm); ``view_steps``: march steps
    per view ray (default 32).  ``table_zenith`` (sky rows, ground rows) and
    ``table_azimuth`` (columns) size the 2D table; by default they follow the sun
    (:func:`kernels.sky.table.default_table_size`: finer once the Earth's shadow is in the
    sky).  ``progress(fraction, message)`` is called between stages.
    """
    started = time.perf_counter()
    report = progress if progress is not None else (lambda fraction, message: None)
    sun = geometry.check_unit_vector(sun_dir, "sun_dir")
    colour_space.xyz_to_rgb_matrix(working_space)  # validates the name
    altitude = check_altitude(altitude_m)
    wavelengths_nm = (spectra.default_wavelengths_nm(DEFAULT_WAVELENGTH_COUNT) if wavelengths is None
                      else spectra.check_wavelengths_nm(wavelengths))
    if wavelengths_nm.size < 2:
        raise ValueError("wavelengths: an RGB bake needs at least 2 wavelengths")
    from ..preetham import Preetham

    if isinstance(model, Preetham):
        width, height = _check_size(width, height, memory_limit_bytes, 4)
        report(0.0, "Preetham sky")
        image = model.equirect_rgb(sun, width, height, working_space)
        sun_lamp = model.sun_lamp(sun, wavelengths_nm, working_space)
        parameters = {"model": "preetham", "turbidity": model.turbidity, "width": width, "height": height,
                      "working_space": working_space}
    elif isinstance(model, Atmosphere):
        default_zenith, default_azimuth = table.default_table_size(geometry.sun_angles_deg(sun)[0])
        table_zenith = default_zenith if table_zenith is None else table_zenith
        sky_rows, ground_rows = (int(table_zenith[0]), int(table_zenith[1]))
        azimuth_columns = int(default_azimuth if table_azimuth is None else table_azimuth)
        width, height = _check_size(width, height, memory_limit_bytes, 3)
        steps = single_scattering.DEFAULT_VIEW_STEPS if view_steps is None else int(view_steps)
        if steps < 1:
            raise ValueError(f"view_steps must be >= 1, got {view_steps}")
        report(0.0, "optics and transmittance table")
        optics = build_optics(model, wavelengths_nm)
        module = native.sky_module(backend)
        lut = optical_depth.column_lut(optics, lut_size, lut_steps, backend)
        r0 = optics.planet_radius_m + altitude
        theta, hits_ground, theta_h = table.zenith_grid(r0, optics.planet_radius_m, sky_rows, ground_rows)
        phi = table.azimuth_grid(azimuth_columns)
        sin_sun = float(np.sqrt(max(0.0, 1.0 - sun[2] ** 2)))
        cos_gamma = np.clip(np.cos(theta)[:, None] * sun[2]
                            + np.sin(theta)[:, None] * sin_sun * np.cos(phi)[None, :], -1.0, 1.0)
        report(0.1, f"single scattering: {theta.size}×{phi.size} rays × {steps} steps × "
                    f"{wavelengths_nm.size} wavelengths")
        if module is not None:
            parts = native.inscatter(module, optics, lut, r0, np.cos(theta), hits_ground, cos_gamma,
                                     sun[2], steps)
        else:
            parts = single_scattering.inscatter_numpy(optics, lut, r0, np.cos(theta), hits_ground,
                                                      cos_gamma, sun[2], steps)
        table_rgb = parts @ colour_space.spectral_to_rgb_matrix(wavelengths_nm, working_space).T
        report(0.6, f"mapping the table to {width}×{height}")
        if module is not None:
            image = native.map_equirect(module, table_rgb, optics.phases, sun, width, height, theta_h,
                                        sky_rows, ground_rows)
        else:
            image = table.map_to_equirect_numpy(table_rgb, optics.phases, theta, sun, width, height,
                                                theta_h, sky_rows, ground_rows, azimuth_columns)
        np.maximum(image, 0.0, out=image)  # gamut: negative RGB of saturated spectra → 0, as Blender does
        report(0.9, "sun")
        sun_lamp = atmosphere_sun(model, sun, altitude, wavelengths_nm, working_space)
        parameters = {"model": "atmosphere", "atmosphere": model.to_dict(), "altitude_m": altitude,
                      "wavelengths_nm": [float(w) for w in wavelengths_nm], "view_steps": steps,
                      "table_zenith": [sky_rows, ground_rows], "table_azimuth": azimuth_columns,
                      "lut_size": [int(lut_size[0]), int(lut_size[1])], "lut_steps": int(lut_steps),
                      "backend": "c" if module is not None else "numpy", "width": width, "height": height,
                      "working_space": working_space}
    else:
        raise ValueError(f"model: expected an Atmosphere or a Preetham model, got {type(model).__name__}")
    mean_luminance, sky_irradiance = image_statistics(image, working_space)
    parameters["sun_direction"] = [float(v) for v in sun]
    report(1.0, "done")
    return SkyBake(image=np.ascontiguousarray(image, dtype=np.float32), sun=sun_lamp,
                   working_space=working_space, parameters=parameters,
                   mean_luminance_cd_m2=mean_luminance, sky_irradiance_w_m2=sky_irradiance,
                   seconds=time.perf_counter() - started)
