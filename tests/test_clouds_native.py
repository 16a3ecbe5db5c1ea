"""The C hot loop (kernels/_native/src/clouds.c) computes the NumPy reference's function.

Both paths evaluate the same float64 arithmetic; they may differ by a few ulps where
NumPy's matmul/norm sum in another order, so agreement is asserted to 1e-6 relative
(float32 storage is 6e-8) and exactly for zero/non-zero structure away from the edge.
"""
import math

import numpy as np
import pytest

from kernels import _native
from kernels.clouds import (CloudDescription, MetaElement, NoiseSettings, bake_cloud,
                            load_cloud_preset)
from kernels.clouds import bricks, evaluate, vdb_io

FULL_NOISE = NoiseSettings(warp_amplitude_m=6.0, warp_wavelength_m=40.0, warp_octaves=2,
                           detail_wavelength_m=18.0, octaves=6, worley_wavelength_m=22.0,
                           worley_octaves=2, billow_mix=0.5, erosion=0.7, density_modulation=0.3)


def all_kinds_cloud(noise):
    quat = np.array([0.8, 0.2, -0.3, 0.4])
    elements = [
        MetaElement("BALL", (0.0, 0.0, 0.0), 60.0, stiffness=2.5),
        MetaElement("ELLIPSOID", (45.0, 10.0, 5.0), 40.0, size_m=(1.5, 0.8, 0.6), rotation_wxyz=quat),
        MetaElement("CAPSULE", (-40.0, 30.0, 0.0), 25.0, size_m=(30.0, 0, 0), rotation_wxyz=quat[::-1]),
        MetaElement("PLANE", (0.0, -50.0, -10.0), 15.0, size_m=(30.0, 20.0, 0)),
        MetaElement("CUBE", (10.0, 40.0, 30.0), 15.0, size_m=(10.0, 5.0, 8.0), stiffness=1.5),
        MetaElement("BALL", (0.0, 0.0, 30.0), 30.0, negative=True),
    ]
    return CloudDescription(elements, noise=noise)


def both_paths(description, voxel, seed):
    margin = description.noise.warp_amplitude_m
    layout = bricks.plan_bricks(description, voxel, margin, 2 ** 31)
    stop = layout.brick_count
    reference = evaluate.evaluate_chunk_numpy(description, layout, 0, stop, voxel, seed)
    native = evaluate.evaluate_chunk_c(description, layout, 0, stop, voxel, seed)
    return reference, native


def test_the_extension_is_built():
    assert _native.load("clouds") is not None


@pytest.mark.parametrize("noise", [NoiseSettings.none(), FULL_NOISE,
                                   FULL_NOISE.__class__(octaves=0, billow_mix=1.0, erosion=1.0,
                                                        worley_octaves=1, worley_wavelength_m=9.0)])
def test_c_and_numpy_agree_on_every_kind_and_noise(noise):
    reference, native = both_paths(all_kinds_cloud(noise), 4.0, seed=17)
    assert np.count_nonzero(reference) > 2000
    np.testing.assert_allclose(native, reference, rtol=1e-6, atol=1e-12)
    # Zero / non-zero structure agrees except where a few-ulp difference crosses the
    # prune tolerance or the threshold.
    assert np.mean((native > 0) != (reference > 0)) < 1e-4


def test_c_and_numpy_agree_on_a_placed_preset():
    description = load_cloud_preset("cumulus-congestus").placed(center_m=(3000.0, -1000.0, 1200.0),
                                                                 size_m=300.0, rotation_z_rad=1.0)
    reference, native = both_paths(description, 6.0, seed=4)
    assert np.count_nonzero(reference) > 5000
    np.testing.assert_allclose(native, reference, rtol=1e-6, atol=1e-12)


def test_c_bake_equals_numpy_bake(tmp_path):
    description = all_kinds_cloud(FULL_NOISE)
    a = bake_cloud(description, voxel_size_m=5.0, seed=2, out_path=tmp_path / "n.vdb", backend="numpy")
    b = bake_cloud(description, voxel_size_m=5.0, seed=2, out_path=tmp_path / "c.vdb", backend="c")
    assert a.content_hash == b.content_hash  # the backend is not part of the content
    assert abs(a.active_voxel_count - b.active_voxel_count) <= a.active_voxel_count * 1e-4
    lo = (-40, -40, -40)
    dense = []
    for path in (a.path, b.path):
        out = np.zeros((80, 80, 80), dtype=np.float32)
        vdb_io.read_density(path).copyToArray(out, ijk=lo)
        dense.append(out)
    np.testing.assert_allclose(dense[1], dense[0], rtol=1e-6, atol=1e-12)


def test_c_rejects_inconsistent_arrays():
    module = _native.require("clouds")
    description = all_kinds_cloud(NoiseSettings.none())
    layout = bricks.plan_bricks(description, 8.0, 0.0, 2 ** 31)
    elements, parameters, keys = (evaluate.pack_elements(description.elements),
                                  evaluate.pack_parameters(description, 8.0),
                                  evaluate.pack_stream_keys(description, 0))
    out = np.zeros((layout.brick_count, 8, 8, 8), dtype=np.float32)  # empty() may hold NaN bit patterns
    bad_ids = layout.element_ids.copy()
    bad_ids[0] = len(description.elements)
    with pytest.raises(ValueError, match="element_ids"):
        module.evaluate_bricks(layout.bricks, layout.offsets, bad_ids, elements, parameters, keys, out)
    with pytest.raises(ValueError, match="out"):
        module.evaluate_bricks(layout.bricks, layout.offsets, layout.element_ids, elements, parameters,
                               keys, out.astype(np.float64))
    with pytest.raises(ValueError, match="shapes"):
        module.evaluate_bricks(layout.bricks, layout.offsets, layout.element_ids, elements,
                               parameters[:-1], keys, out)


def test_threads_do_not_change_the_result(tmp_path):
    description = all_kinds_cloud(FULL_NOISE)
    layout = bricks.plan_bricks(description, 4.0, FULL_NOISE.warp_amplitude_m, 2 ** 31)
    one = np.concatenate([s for _, _, s in evaluate.iter_chunks(description, layout, 4.0, 9, "c",
                                                                chunk_bricks=16, threads=1)])
    two = np.concatenate([s for _, _, s in evaluate.iter_chunks(description, layout, 4.0, 9, "c",
                                                                chunk_bricks=16, threads=2)])
    np.testing.assert_array_equal(one, two)
    assert math.isfinite(float(one.sum()))


def test_skyaddon_native_0_forces_the_numpy_path(monkeypatch, tmp_path):
    monkeypatch.setenv("SKYADDON_NATIVE", "0")
    assert evaluate.resolve_backend("auto") == "numpy"
    with pytest.raises(ImportError, match="SKYADDON_NATIVE"):
        evaluate.resolve_backend("c")
    result = bake_cloud(all_kinds_cloud(NoiseSettings.none()), voxel_size_m=6.0,
                        out_path=tmp_path / "numpy.vdb")
    assert result.backend == "numpy" and result.active_voxel_count > 0
