"""OpenEXR writer: exact round trip, and readable by OpenImageIO (Blender's reader)."""
import os

import numpy as np
import pytest

from kernels import exr


@pytest.mark.parametrize("half", [False, True])
@pytest.mark.parametrize("compression", ["zip", "none"])
def test_round_trip_through_own_reader(tmp_path, half, compression):
    rng = np.random.default_rng(0)
    image = (rng.random((37, 53, 3)) * 1000).astype(np.float32)
    path = exr.write_exr(str(tmp_path / "a.exr"), image, half=half, compression=compression)
    back = exr.read_exr(path)
    expected = image.astype(np.float16).astype(np.float32) if half else image
    np.testing.assert_array_equal(back, expected)


def test_write_is_atomic_and_leaves_no_temp_files(tmp_path):
    path = tmp_path / "sky.exr"
    exr.write_exr(str(path), np.ones((4, 8, 3), np.float32))
    assert os.listdir(tmp_path) == ["sky.exr"]
    with pytest.raises(ValueError, match="NaN"):
        exr.write_exr(str(path), np.full((4, 8, 3), np.nan, np.float32))
    assert os.listdir(tmp_path) == ["sky.exr"]
    np.testing.assert_array_equal(exr.read_exr(str(path)), 1.0)


def test_bad_shapes_are_rejected():
    with pytest.raises(ValueError, match="shape"):
        exr.encode_exr(np.zeros((4, 4)))


@pytest.mark.blender
@pytest.mark.parametrize("half", [False, True])
def test_openimageio_reads_our_files(tmp_path, half):
    import bpy

    bpy.utils.expose_bundled_modules()
    import OpenImageIO as oiio

    rng = np.random.default_rng(1)
    image = (rng.random((20, 40, 3)) * 50).astype(np.float32)
    image[3, 7] = (1e4, 0.0, 2.5)
    path = exr.write_exr(str(tmp_path / "b.exr"), image, half=half)
    buffer = oiio.ImageBuf(path)
    assert buffer.spec().width == 40 and buffer.spec().height == 20
    assert [buffer.spec().channelnames[i] for i in range(3)] == ["R", "G", "B"]
    pixels = buffer.get_pixels(oiio.FLOAT)
    expected = image.astype(np.float16).astype(np.float32) if half else image
    np.testing.assert_array_equal(pixels[:, :, :3], expected)
