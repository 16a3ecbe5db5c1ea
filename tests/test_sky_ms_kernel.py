"""Multiple-scattering kernel mechanics: C = NumPy, "off" is single scattering bit for bit,
the content-hash cache (memory and verified disk files), settings validation, the CLI."""
import dataclasses
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kernels import atmosphere, colour_space, limits, pages, sky
from kernels.sky import (geometry, ms_accurate, ms_cache, ms_fast, ms_grid, multiple_scattering as ms, native,
                         optical_depth, table)
from kernels.sky.optics import build_optics
from kernels.sky.radiance import check_directions

SMALL = ms_grid.TableSize(altitudes=6, sun_zenith=8, view_zenith=9, azimuth=5, quadrature=3, steps=6)
SMALL_ACCURATE = ms.Settings("accurate", table_size=SMALL, max_order=4, gather_steps=8)
SMALL_FAST = ms.Settings("fast", fast_size=(8, 8), gather_steps=8)
WAVELENGTHS = np.linspace(360.0, 830.0, 5)


def _views(count, seed=3):
    rng = np.random.default_rng(seed)
    views = rng.normal(size=(count, 3))
    return views / np.linalg.norm(views, axis=1, keepdims=True)


@pytest.mark.parametrize("settings", [SMALL_ACCURATE, SMALL_FAST], ids=["accurate", "fast"])
@pytest.mark.parametrize("preset, elevation, altitude", [("earth-hazy", 20.0, 0.0), ("urban-smog", -5.0, 10e3),
                                                         ("bruneton-2017-demo", 60.0, 150e3)])
def test_c_and_numpy_paths_agree(settings, preset, elevation, altitude):
    model = atmosphere.load_preset(preset)
    views, sun = _views(24), sky.sun_direction(elevation, 30.0)
    ms_cache.clear_memory()
    c = sky.spectral_radiance(model, WAVELENGTHS, views, sun, altitude, backend="c", multiple_scattering=settings)
    numpy_ = sky.spectral_radiance(model, WAVELENGTHS, views, sun, altitude, backend="numpy",
                                   multiple_scattering=settings)
    off = sky.spectral_radiance(model, WAVELENGTHS, views, sun, altitude, backend="c", multiple_scattering="off")
    assert np.all(np.isfinite(c)) and np.all(c >= 0)
    assert np.max(np.abs(c - numpy_) / np.maximum(numpy_, 1e-12 * numpy_.max())) <= 1e-9
    assert np.max(c - off) > 0.01 * np.max(off)           # multiple scattering is really there


def test_c_and_numpy_tables_agree():
    optics = build_optics(atmosphere.load_preset("earth-clear").with_ground_albedo(0.7), WAVELENGTHS)
    lut = optical_depth.column_lut(optics, backend="numpy")
    results = [ms.tables(optics, SMALL_ACCURATE, lut, backend=b) for b in ("c", "numpy")]
    a, b = results[0].scattering(), results[1].scattering()
    assert np.max(np.abs(a - b)) <= 1e-10 * b.max()
    assert np.allclose(results[0].ground_irradiance, results[1].ground_irradiance, rtol=1e-10, atol=0)
    fast = [ms.tables(optics, SMALL_FAST, lut, backend=b) for b in ("c", "numpy")]
    assert np.allclose(fast[0].psi, fast[1].psi, rtol=1e-11, atol=0)
    assert np.allclose(fast[0].ground_irradiance, fast[1].ground_irradiance, rtol=1e-11, atol=0)


def _single_scattering_bake(model, sun, width, height):
    """The equirect of single scattering assembled from its primitives, as the bake did before."""
    wavelengths = np.linspace(360.0, 830.0, 32)
    optics = build_optics(model, wavelengths)
    module = native.sky_module("c")
    lut = optical_depth.column_lut(optics, backend="c")
    (sky_rows, ground_rows), columns = table.default_table_size(geometry.sun_angles_deg(sun)[0])
    theta, hits, theta_h = table.zenith_grid(optics.planet_radius_m, optics.planet_radius_m, sky_rows, ground_rows)
    phi = table.azimuth_grid(columns)
    sin_sun = np.sqrt(1.0 - sun[2] ** 2)
    cos_gamma = np.clip(np.cos(theta)[:, None] * sun[2] + np.sin(theta)[:, None] * sin_sun * np.cos(phi)[None, :],
                        -1.0, 1.0)
    parts = native.inscatter(module, optics, lut, optics.planet_radius_m, np.cos(theta), hits, cos_gamma, sun[2], 32)
    table_rgb = parts @ colour_space.spectral_to_rgb_matrix(wavelengths, "Linear Rec.709").T
    image = native.map_equirect(module, table_rgb, optics.phases, sun, width, height, theta_h, sky_rows, ground_rows)
    return np.maximum(image, 0.0)


@pytest.mark.parametrize("elevation", [35.0, -3.0])
def test_off_is_single_scattering_bit_for_bit(elevation):
    model = atmosphere.load_preset("earth-clear")
    sun = geometry.check_unit_vector(sky.sun_direction(elevation, 100.0), "sun")
    off = sky.bake_equirect(model, sun, 64, 32, backend="c", multiple_scattering="off")
    assert np.array_equal(off.image, _single_scattering_bake(model, sun, 64, 32))
    raw_views, raw_sun = _views(16), sky.sun_direction(elevation, 100.0)
    radiance = sky.spectral_radiance(model, WAVELENGTHS, raw_views, raw_sun, 0.0, backend="c",
                                     multiple_scattering="off")
    views, sun = check_directions(raw_views), geometry.check_unit_vector(raw_sun, "sun_dir")
    optics = build_optics(model, WAVELENGTHS)
    r0 = optics.planet_radius_m
    parts = native.inscatter(native.sky_module("c"), optics, optical_depth.column_lut(optics), r0, views[:, 2],
                             views[:, 2] < geometry.horizon_mu(r0, r0), np.clip(views @ sun, -1, 1)[:, None],
                             sun[2], 32)[:, 0]
    expected = np.zeros_like(radiance)
    for s, phase in enumerate(optics.phases):
        expected += phase(np.clip(views @ sun, -1, 1))[:, None] * parts[:, s, :]
    assert np.array_equal(radiance, expected + parts[:, -1, :])


def test_bake_adds_multiple_scattering_and_keeps_the_sun_lamp():
    model = atmosphere.load_preset("earth-clear")
    sun = sky.sun_direction(25.0, 200.0)
    off = sky.bake_equirect(model, sun, 64, 32, multiple_scattering="off")
    on = sky.bake_equirect(model, sun, 64, 32, multiple_scattering=SMALL_ACCURATE)
    assert on.sun.irradiance_w_m2 == off.sun.irradiance_w_m2 and on.sun.color_rgb == off.sun.color_rgb
    assert on.mean_luminance_cd_m2 > 1.2 * off.mean_luminance_cd_m2
    assert np.all(on.image >= off.image - 1e-6 * off.image.max())
    assert on.parameters["multiple_scattering"]["method"] == "accurate"
    assert on.parameters["multiple_scattering"]["orders"] >= 2


def test_disk_cache_is_verified_before_reuse(tmp_path, monkeypatch):
    optics = build_optics(atmosphere.load_preset("earth-clear"), WAVELENGTHS)
    lut = optical_depth.column_lut(optics)
    ms_cache.clear_memory()
    first = ms.tables(optics, SMALL_ACCURATE, lut, cache_dir=str(tmp_path))
    files = list(tmp_path.glob("ms-*.npz"))
    assert len(files) == 1 and not list(tmp_path.glob("*.tmp"))
    calls = []
    original = ms_accurate.compute
    monkeypatch.setattr(ms_accurate, "compute", lambda *a, **k: calls.append(1) or original(*a, **k))
    ms_cache.clear_memory()
    again = ms.tables(optics, SMALL_ACCURATE, lut, cache_dir=str(tmp_path))
    assert not calls and np.array_equal(again.scattering_ms, first.scattering_ms)
    data = bytearray(files[0].read_bytes())
    data[len(data) // 2] ^= 0xFF                                    # one flipped byte in the middle
    files[0].write_bytes(bytes(data))
    ms_cache.clear_memory()
    repaired = ms.tables(optics, SMALL_ACCURATE, lut, cache_dir=str(tmp_path))
    assert calls == [1] and np.array_equal(repaired.scattering_ms, first.scattering_ms)
    assert ms_cache.read(str(tmp_path), files[0].name[3:-4]) is not None      # the bad file was replaced
    files[0].write_bytes(b"not a zip")
    ms_cache.clear_memory()
    ms.tables(optics, SMALL_ACCURATE, lut, cache_dir=str(tmp_path))
    assert calls == [1, 1]


def test_tables_are_checked_finite_once_and_kept_read_only():
    """The gather's C transport skips its check of the tables' values only for tables found
    finite when made and unchanged since (read-only); any other table is still checked."""
    optics = build_optics(atmosphere.load_preset("earth-clear"), WAVELENGTHS)
    lut = optical_depth.column_lut(optics)
    tables = ms.tables(optics, SMALL_ACCURATE, lut)
    with pytest.raises(ValueError, match="read-only"):
        tables.scattering_ms[0, 0, 0, 0, 0, 0] = 1.0
    bad = np.array(tables.scattering_ms)
    bad[0, 1, 2, 3, 4, 0] = np.nan
    with pytest.raises(ValueError, match="multiple_scattering.scattering_ms: must be finite"):
        dataclasses.replace(tables, scattering_ms=bad)
    source = ms.gather_source(tables, optics)
    assert source.tables_finite
    rays = (np.full(3, optics.planet_radius_m), np.array([0.9, 0.1, -0.5]), np.array([False, False, True]),
            [0.5], [[1.0, 0.0]] * 3)
    c = ms.ms_native.transport_c(optics, *rays, source, 8)
    assert np.allclose(c, ms.ms_transport.transport_numpy(optics, *rays, source, 8), rtol=1e-9, atol=0)
    declared = dataclasses.replace(source, tables=bad, tables_finite=True)     # writable: not believed
    with pytest.raises(ValueError, match="tables: must be finite"):
        ms.ms_native.transport_c(optics, *rays, declared, 8)


def _dense_phase_matrices(grid, phases, n=ms_accurate.PHASE_SUBSAMPLES):
    """The phase matrices by their definition, entry by entry: the phase function averaged over
    each incident cell (n × n sub-points in μ and φ, both ±φ halves of the folded azimuth),
    rows scaled to sum to 1 (S, n_r, n_θ·n_φ, n_q·n_φ)."""
    frac = (np.arange(n) + 0.5) / n
    mu_out = np.cos(grid.view_zenith_rad)[:, None]
    sin_out = np.sqrt(1.0 - mu_out ** 2)
    half = 0.5 * np.pi / (grid.size.azimuth - 1)
    phi_lo = np.maximum(grid.azimuth_rad - half, 0.0)
    phi_hi = np.minimum(grid.azimuth_rad + half, np.pi)
    phi_sub = phi_lo[:, None] + (phi_hi - phi_lo)[:, None] * frac[None, :]
    phi_width = ((phi_hi - phi_lo) / n)[:, None]
    out = []
    for phase in phases:
        per_radius = []
        for edges in grid.quad_edges:
            mu_sub = edges[:-1, None] + np.diff(edges)[:, None] * frac[None, :]
            sin_sub = np.sqrt(1.0 - mu_sub ** 2)
            total = 0.0
            for sign in (1.0, -1.0):
                cos_theta = (mu_out[:, :, None, None, None, None] * mu_sub[None, None, :, :, None, None]
                             + sin_out[:, :, None, None, None, None] * sin_sub[None, None, :, :, None, None]
                             * np.cos(grid.azimuth_rad[None, :, None, None, None, None]
                                      - sign * phi_sub[None, None, None, None, :, :]))
                total = total + phase(np.clip(cos_theta, -1.0, 1.0))
            weighted = total * (np.diff(edges) / n)[None, None, :, None, None, None] * phi_width[None, None, None, None]
            matrix = weighted.sum(axis=(3, 5)).reshape(mu_out.size * grid.size.azimuth, -1)
            per_radius.append(matrix / matrix.sum(axis=1, keepdims=True))
        out.append(per_radius)
    return np.array(out)


@pytest.mark.parametrize("azimuth", [5, 9])
def test_phase_product_per_azimuthal_mode_is_the_dense_product(azimuth):
    """The tables' angular integral C = P·L done per azimuthal Fourier mode (the matrices are
    circulant in φ − φ′) equals the dense product with the cell-averaged phase matrices, its
    column sums give C's sums over directions, and a uniform field scatters into itself
    (the rows sum to 1: energy is conserved)."""
    optics = build_optics(atmosphere.load_preset("earth-hazy"), WAVELENGTHS)
    size = dataclasses.replace(SMALL, azimuth=azimuth)
    grid = ms_grid.make_grid(optics.planet_radius_m, optics.top_radius_m, size)
    dense = _dense_phase_matrices(grid, optics.phases)
    operator = ms_accurate.phase_operator(grid, optics.phases)
    n_r, n_q = size.altitudes, grid.quad_mu.shape[1]
    field = np.random.default_rng(5).random((n_r * n_q, size.sun_zenith, azimuth, WAVELENGTHS.size))
    scale = np.random.default_rng(6).uniform(0.5, 2.0, (n_r, size.sun_zenith))
    scaled = (field.reshape(n_r, n_q, size.sun_zenith, azimuth, -1) * scale[:, None, :, None, None])
    expected = np.matmul(dense, scaled.transpose(0, 1, 3, 2, 4).reshape(n_r, n_q * azimuth, -1)[None])
    expected = expected.reshape(dense.shape[0], n_r, size.view_zenith, azimuth, size.sun_zenith, -1)
    result = ms_accurate.convolve(grid, operator, field, scale)
    assert np.max(np.abs(result - expected)) <= 1e-13 * expected.max()
    sums = ms_accurate.column_sums(grid, operator, field)
    assert np.allclose(sums, ms_accurate.convolve(grid, operator, field).sum(axis=(0, 2, 3)), rtol=1e-12, atol=0)
    uniform = ms_accurate.convolve(grid, operator, np.ones_like(field))
    assert np.allclose(uniform, 1.0, rtol=1e-13, atol=0)


def test_small_pages_restores_numpy_advice():
    # The pinned NumPy (requirements.txt) has the switch; without it
    # small_pages would silently do nothing and a new atmosphere's tables would take up to
    # twice as long (docs/BENCHMARKS.md), so its absence is a failure, not a skip.
    setter = pages._madvise_hugepage_setter()
    assert setter is not None, "numpy: no _set_madvise_hugepage switch (kernels.pages.small_pages would do nothing)"
    before = setter(True)
    try:
        with pages.small_pages():
            with pages.small_pages():
                assert setter(False) is False          # off inside (nested too)
            assert setter(False) is False
        assert setter(True) is True                    # back on after the last one left
    finally:
        setter(before)


def test_cache_key_follows_every_input():
    model = atmosphere.load_preset("earth-clear")
    base = build_optics(model, WAVELENGTHS)
    key = ms_cache.content_key(base, SMALL_ACCURATE.table_key())
    assert key == ms_cache.content_key(build_optics(model, WAVELENGTHS), SMALL_ACCURATE.table_key())
    variants = [build_optics(model.with_ground_albedo(0.31), WAVELENGTHS),
                build_optics(model, np.linspace(361.0, 829.0, WAVELENGTHS.size)),
                build_optics(model.with_density_multipliers({"aerosol": 1.01}), WAVELENGTHS),
                dataclasses.replace(base, ground_albedo_spectrum=np.linspace(0.2, 0.4, WAVELENGTHS.size))]
    keys = {ms_cache.content_key(v, SMALL_ACCURATE.table_key()) for v in variants}
    keys.add(ms_cache.content_key(base, dataclasses.replace(SMALL_ACCURATE, max_order=5).table_key()))
    assert key not in keys and len(keys) == 5


def test_spectral_ground_albedo():
    model = atmosphere.load_preset("earth-clear").with_ground_albedo(0.3)
    optics = build_optics(model, WAVELENGTHS)
    lut = optical_depth.column_lut(optics)
    scalar = ms.tables(optics, SMALL_ACCURATE, lut)
    flat = ms.tables(dataclasses.replace(optics, ground_albedo_spectrum=np.full(WAVELENGTHS.size, 0.3)),
                     SMALL_ACCURATE, lut)
    assert np.allclose(flat.scattering(), scalar.scattering(), rtol=1e-12, atol=0)
    red = np.where(WAVELENGTHS > 600, 0.6, 0.3)
    reddened = ms.tables(dataclasses.replace(optics, ground_albedo_spectrum=red), SMALL_ACCURATE, lut)
    # Each wavelength is its own transport problem: the blue stays (to within the lookups'
    # wavelength-mean scale, interpolated in log between nodes, ms_accurate.scale_of: ≤ 1.5 %
    # measured; doubling the albedo everywhere raises it by 44-76 % in total), the red ground sends
    # more light back up, part of which the sky returns (ground-sky-ground bounces).
    blue, red_ = WAVELENGTHS < 600, WAVELENGTHS > 600
    a, b = reddened.scattering()[..., blue], scalar.scattering()[..., blue]
    assert np.all(np.abs(a - b) <= 0.02 * b + 1e-6 * b.max())
    assert np.all(reddened.ground_irradiance[:, red_] > scalar.ground_irradiance[:, red_])
    assert np.all(reddened.scattering()[..., red_].sum(axis=(0, 1, 2, 3, 4))
                  > 1.1 * scalar.scattering()[..., red_].sum(axis=(0, 1, 2, 3, 4)))


def test_settings_are_validated():
    with pytest.raises(ValueError, match="multiple_scattering: expected one of"):
        ms.Settings("some")
    with pytest.raises(ValueError, match="table_size.altitudes"):
        ms_grid.TableSize(altitudes=1)
    with pytest.raises(ValueError, match="multiple_scattering.max_order"):
        ms.Settings("accurate", max_order=1)
    with pytest.raises(ValueError, match="unknown field"):
        ms.settings_from({"method": "fast", "orders": 3})
    assert ms.settings_from({"method": "accurate", "table_size": {"altitudes": 7}}).table_size.altitudes == 7
    optics = build_optics(atmosphere.load_preset("earth-clear"), WAVELENGTHS)
    huge = ms.Settings("accurate", table_size=ms_grid.TableSize(400, 400, 400, 40))
    with pytest.raises(limits.TooMuchWork, match="multiple_scattering.table_size: .* of memory"):
        ms.tables(optics, huge, optical_depth.column_lut(optics))
    slow = ms.Settings("accurate", table_size=ms_grid.TableSize(60, 60, 25, 30, 24, 64), max_order=30)
    with pytest.raises(limits.TooMuchWork, match="over the time limit"):
        ms.tables(optics, slow, optical_depth.column_lut(optics), time_limit_s=60.0)


def test_cli_multiple_scattering(tmp_path):
    path = tmp_path / "fast.json"
    subprocess.run([sys.executable, "-m", "kernels.sky", "radiance", "--view", "60,0", "--view", "5,90",
                    "--sun-elevation", "30", "--sun-azimuth", "180",
                    "--wavelengths", "6", "--multiple-scattering", "fast", "--cache-dir", str(tmp_path / "c"),
                    "--out", str(path)], check=True, capture_output=True, cwd=os.getcwd())
    fast = np.array(json.loads(path.read_text())["radiance"])
    views = np.array([sky.sun_direction(60, 0), sky.sun_direction(5, 90)])
    off = sky.spectral_radiance(atmosphere.load_preset("earth-clear"), np.linspace(360, 830, 6), views,
                                sky.sun_direction(30, 180), multiple_scattering="off")
    assert np.all(fast > 1.1 * off)
    assert list((tmp_path / "c").glob("ms-*.npz"))
    bad = subprocess.run([sys.executable, "-m", "kernels.sky", "radiance", "--view", "30,180",
                          "--multiple-scattering", "lots", "--out", str(tmp_path / "x.json")], capture_output=True)
    assert bad.returncode == 2 and b"--multiple-scattering" in bad.stderr


TINY = ms.Settings("accurate", table_size=ms_grid.TableSize(4, 6, 7, 4, 2, 4), max_order=3, gather_steps=4)


@settings(max_examples=25, deadline=None)
@given(air=st.sampled_from([0.0, 1e-3, 1.0, 30.0, 1000.0]), aerosol=st.sampled_from([0.0, 1.0, 1000.0]),
       albedo=st.sampled_from([0.0, 0.5, 1.0]), elevation=st.floats(-30.0, 90.0),
       altitude=st.sampled_from([0.0, 5e3, 99e3, 200e3]), method=st.sampled_from([TINY, "fast"]))
def test_extremes_stay_finite_and_non_negative(air, aerosol, albedo, elevation, altitude, method):
    model = (atmosphere.load_preset("earth-clear").with_ground_albedo(albedo)
             .with_density_multipliers({"air": air, "aerosol": aerosol}))
    views = np.vstack([_views(12, seed=5), [[0, 0, 1.0], [1.0, 0, 0], [0, 1.0, -1e-9], [0, 0, -1.0]]])
    total = sky.spectral_radiance(model, np.array([360.0, 830.0]), views, sky.sun_direction(elevation, 0.0),
                                  altitude, multiple_scattering=method)
    single = sky.spectral_radiance(model, np.array([360.0, 830.0]), views, sky.sun_direction(elevation, 0.0),
                                   altitude, multiple_scattering="off")
    assert np.all(np.isfinite(total)) and np.all(total >= single - 1e-12 * max(float(single.max()), 1e-30))
