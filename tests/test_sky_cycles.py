"""Our equirect pixel→direction mapping is the one Cycles' Environment Texture uses.

An EXR with one red and one green marker pixel in known, asymmetric directions is loaded
into a world's Environment Texture; Cycles renders a narrow camera pointed at the red
marker's direction (computed with kernels.sky.equirect_directions); the red blob must sit
at the image centre, the green one (another direction) must be elsewhere as predicted.
A mirrored or rotated mapping would put the red marker out of view.
"""
import math

import numpy as np
import pytest

from kernels import exr, sky

pytestmark = [pytest.mark.blender, pytest.mark.render]

WIDTH, HEIGHT = 72, 36  # 5° per texel
RENDER = 32
FOV_DEG = 40.0


def _render_world(tmp_path, texture_path, look_dir):
    import bpy
    from mathutils import Vector

    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 4
    scene.cycles.use_denoising = False
    scene.render.resolution_x = scene.render.resolution_y = RENDER
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = False
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.render.filepath = str(tmp_path / "render.exr")

    world = bpy.data.worlds.new("marker")
    scene.world = world
    world.cycles.sampling_method = "NONE"  # no importance map: nothing is lit, only seen
    nodes = world.node_tree.nodes
    environment = nodes.new("ShaderNodeTexEnvironment")
    environment.image = bpy.data.images.load(str(texture_path))
    environment.interpolation = "Closest"
    environment.projection = "EQUIRECTANGULAR"
    background = nodes.get("Background") or nodes.new("ShaderNodeBackground")
    output = nodes.get("World Output") or nodes.new("ShaderNodeOutputWorld")
    world.node_tree.links.new(environment.outputs["Color"], background.inputs["Color"])
    world.node_tree.links.new(background.outputs["Background"], output.inputs["Surface"])

    camera_data = bpy.data.cameras.new("camera")
    camera_data.angle = math.radians(FOV_DEG)
    camera = bpy.data.objects.new("camera", camera_data)
    scene.collection.objects.link(camera)
    camera.rotation_mode = "QUATERNION"
    camera.rotation_quaternion = Vector(look_dir).to_track_quat("-Z", "Y")
    scene.camera = camera
    bpy.ops.render.render(write_still=True)

    bpy.utils.expose_bundled_modules()
    import OpenImageIO as oiio

    pixels = oiio.ImageBuf(str(tmp_path / "render.exr")).get_pixels(oiio.FLOAT)
    return pixels[:, :, :3], camera.matrix_world.copy()


def _centroid(channel):
    total = channel.sum()
    rows, cols = np.indices(channel.shape)
    return (rows * channel).sum() / total, (cols * channel).sum() / total


def _project(camera_matrix, direction):
    """Pixel (row, col) where a direction lands for the pinhole camera (row 0 at the top)."""
    rotation = np.array(camera_matrix.to_3x3())
    local = rotation.T @ np.asarray(direction)
    if local[2] >= 0:
        return None
    focal = (RENDER / 2) / math.tan(math.radians(FOV_DEG) / 2)
    x = local[0] / -local[2] * focal
    y = local[1] / -local[2] * focal
    return RENDER / 2 - y - 0.5, RENDER / 2 + x - 0.5


def test_marker_pixels_render_where_our_mapping_says(tmp_path):
    texture = np.zeros((HEIGHT, WIDTH, 3), np.float32)
    red_pixel = (11, 49)     # elevation 32.5°, atan2 angle −72.5° (between +X and −Y)
    green_pixel = (14, 45)   # 17.5° elevation, 15° beside it
    texture[red_pixel] = (500.0, 0.0, 0.0)
    texture[green_pixel] = (0.0, 500.0, 0.0)
    path = exr.write_exr(str(tmp_path / "markers.exr"), texture)
    directions = sky.equirect_directions(WIDTH, HEIGHT)
    red_dir = directions[red_pixel]
    green_dir = directions[green_pixel]

    pixels, camera_matrix = _render_world(tmp_path, path, red_dir)
    red_row, red_col = _centroid(pixels[:, :, 0])
    centre = (RENDER - 1) / 2
    assert abs(red_row - centre) < 1.5 and abs(red_col - centre) < 1.5, (red_row, red_col)

    expected_green = _project(camera_matrix, green_dir)
    assert expected_green is not None
    green_row, green_col = _centroid(pixels[:, :, 1])
    assert abs(green_row - expected_green[0]) < 1.5 and abs(green_col - expected_green[1]) < 1.5
    # the u, v of our helper match the Cycles formula for these directions
    u, v = sky.direction_to_equirect_uv(red_dir)
    assert u == pytest.approx((red_pixel[1] + 0.5) / WIDTH) and v == pytest.approx(1 - (red_pixel[0] + 0.5) / HEIGHT)
