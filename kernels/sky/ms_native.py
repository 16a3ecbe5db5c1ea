"""Calls into the C extension ``_sky_ms`` (kernels/_native/src/sky_ms.c), split over threads.

:func:`transport_c` has the signature of :func:`kernels.sky.ms_transport.transport_numpy`
and computes the same thing; the rays are shared out interleaved between the threads of
kernels.sky.native's split (the thread policy of :mod:`kernels._native`), each of which
releases the GIL.
"""
import numpy as np

from .. import _native
from . import ms_transport, native

MODES = {"sun": 0, "table": 1, "psi": 2, "unit": 3}


def ms_module(backend="auto"):
    """The ``_sky_ms`` module for ``backend`` "auto" (C when built) / "c", or None for "numpy"."""
    return _native.backend_module("sky_ms", backend)


def _f64(array, ndim):
    value = np.ascontiguousarray(array, dtype=np.float64)
    return value.reshape((1,) * (ndim - value.ndim) + value.shape) if value.ndim < ndim else value


def _dummy(ndim):
    return np.zeros((2,) * ndim)


def _checked(tables, declared):
    """Whether ``tables`` may skip the C check of finite values: declared finite by its maker and
    still read-only (so not changed since; :class:`kernels.sky.ms_accurate.AccurateTables`)."""
    return bool(declared) and isinstance(tables, np.ndarray) and not tables.flags.writeable


def transport_c(optics, ray_r, ray_mu, ray_hits_ground, combo_mu_s, combo_cos_phi, source, steps, module=None):
    """The C path of :func:`kernels.sky.ms_transport.transport_numpy` (same arguments and result)."""
    module = module if module is not None else _native.require("sky_ms")
    ray_r = np.ascontiguousarray(ray_r, dtype=np.float64).ravel()
    rays = ray_r.size
    ray_mu = np.ascontiguousarray(ray_mu, dtype=np.float64).ravel()
    hits = np.ascontiguousarray(ray_hits_ground, dtype=np.uint8).ravel()
    mu_s = np.ascontiguousarray(np.broadcast_to(np.asarray(combo_mu_s, dtype=np.float64),
                                                (rays, np.shape(combo_mu_s)[-1])))
    cos_phi = np.ascontiguousarray(np.broadcast_to(np.asarray(combo_cos_phi, dtype=np.float64),
                                                   (rays, np.shape(combo_cos_phi)[-1])))
    wavelengths = optics.wavelengths_nm.size
    out = np.zeros((rays, mu_s.shape[1], cos_phi.shape[1], wavelengths))
    if rays == 0:
        return out
    scattering = np.ascontiguousarray(optics.scattering_per_m, dtype=np.float64).reshape(-1, wavelengths)
    albedo = source.ground_albedo if source.ground_albedo is not None else np.zeros(wavelengths)
    if source.kind == "sun":
        kinds, g, tables, lengths = native.phase_arrays(source.phases)
        lut = source.lut.table
    else:
        kinds = np.zeros(scattering.shape[0], np.int32)
        g = np.zeros(scattering.shape[0])
        tables, lengths = np.zeros((1, 2)), np.zeros(scattering.shape[0], np.int32)
        lut = _dummy(3)
    table = _f64(source.tables, 6) if source.kind == "table" else _dummy(6)
    sun_nodes = _f64(source.grid.sun_offset_rad, 1) if source.kind == "table" else _dummy(1)
    view_nodes = _f64(source.grid.view_zenith_rad, 1) if source.kind == "table" else _dummy(1)
    log_scale = _f64(source.table_log_scale, 2) if source.kind == "table" else _dummy(2)
    psi = _f64(source.psi, 3) if source.kind == "psi" else _dummy(3)
    if source.kind in ("table", "psi"):
        ground_nodes = _f64(source.ground_nodes_rad, 1)
        ground = _f64(ms_transport.ground_log(source.ground_irradiance), 2)
    else:
        ground_nodes, ground = _dummy(1), _dummy(2)
    arguments = (ray_r, ray_mu, hits, mu_s, cos_phi, float(optics.planet_radius_m), float(optics.top_radius_m),
                 int(steps), MODES[source.kind], _f64(optics.layers, 3),
                 np.ascontiguousarray(optics.layer_counts, dtype=np.int32), _f64(optics.extinction_per_m, 2),
                 scattering, np.ascontiguousarray(optics.scattering_species, dtype=np.int32),
                 _f64(optics.solar_irradiance_w_m2_nm, 1), _f64(albedo, 1), np.ascontiguousarray(lut),
                 kinds, _f64(g, 1), _f64(tables, 2), lengths, table, log_scale, sun_nodes, view_nodes, psi,
                 ground_nodes, ground, int(source.kind == "table" and _checked(source.tables, source.tables_finite)))
    native._run_split(lambda begin, stride: module.transport(out, *arguments, begin, stride), rays)
    return out
