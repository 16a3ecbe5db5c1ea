"""Two abutting cloud volumes 20 km from the origin, rendered: their shared boundary plane.

Two uniform boxes of σt = 0.01 m⁻¹, each 100 m deep along the view, on the 5 m lattice a bake
gives them, touch at x = 20.1 km.  An orthographic camera looks through both along +x, with no
light and no bounces, so each pixel's alpha is the opacity 1 − exp(−σt·200 m) = 1 − e⁻² (Beer–
Lambert).  At that distance Cycles' own 1 mm offsets between volumes are below float32's
resolution and the shared plane is crossed twice at one distance; with the shifts of
kernels.clouds.separation (as the bake applies them) the opacity is right.
Tiny renders: 24×24 pixels, 4 samples.
"""
import math

import bpy
import numpy as np
import pytest

pytestmark = [pytest.mark.blender, pytest.mark.render]

from addon_helpers import enable_addon, reset_scene  # noqa: E402
from kernels.clouds import separation, vdb_io  # noqa: E402

VOXEL_M = 5.0
SIGMA_PER_M = 0.01
FIRST_I = 4000            # 20 km from the origin
DEPTH, SIDE = 20, 40      # voxels along the view, across it
RESOLUTION = 24


def _box(folder, name, first_i):
    grid = vdb_io.new_density_grid(VOXEL_M)
    grid.copyFromArray(np.full((DEPTH, SIDE, SIDE), SIGMA_PER_M, np.float32),
                       ijk=(first_i, -SIDE // 2, -SIDE // 2), tolerance=0.0)
    path = str(folder / f"{name}.vdb")
    vdb_io.write_atomic(path, [grid])
    obj = bpy.data.objects.new(name, bpy.data.volumes.new(name))
    obj.data.filepath = path
    obj.data.render.space = "WORLD"
    material = bpy.data.materials.new(name)
    tree = material.node_tree
    tree.nodes.clear()
    absorb = tree.nodes.new("ShaderNodeVolumeAbsorption")
    absorb.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)       # σa = the grid value
    attribute = tree.nodes.new("ShaderNodeAttribute")
    attribute.attribute_type = "GEOMETRY"
    attribute.attribute_name = vdb_io.GRID_NAME
    tree.links.new(attribute.outputs["Fac"], absorb.inputs["Density"])
    tree.links.new(absorb.outputs[0], tree.nodes.new("ShaderNodeOutputMaterial").inputs["Volume"])
    obj.data.materials.append(material)
    bpy.context.scene.collection.objects.link(obj)
    return obj, (np.array([first_i, -SIDE // 2, -SIDE // 2]) - 0.5) * VOXEL_M, \
        (np.array([first_i + DEPTH, SIDE // 2, SIDE // 2]) - 0.5) * VOXEL_M


def _alpha(scene, path):
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    image = bpy.data.images.load(str(path))
    pixels = np.empty(RESOLUTION * RESOLUTION * 4, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    bpy.data.images.remove(image)
    return pixels.reshape(RESOLUTION, RESOLUTION, 4)[..., 3]


def test_abutting_volumes_far_from_the_origin_render_their_opacity_once_shifted(tmp_path):
    enable_addon()
    scene = reset_scene()
    a, a_lo, a_hi = _box(tmp_path, "A", FIRST_I)
    b, b_lo, b_hi = _box(tmp_path, "B", FIRST_I + DEPTH)
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    camera.data.type = "ORTHO"
    camera.data.ortho_scale = 100.0           # inside the boxes' 200 m sides
    camera.data.clip_end = 1e5
    camera.location = (FIRST_I * VOXEL_M - 1000.0, 0.0, 0.0)
    camera.rotation_euler = (math.pi / 2.0, 0.0, -math.pi / 2.0)      # looking along +x
    scene.collection.objects.link(camera)
    scene.camera = camera
    scene.world = bpy.data.worlds.new("Black")
    scene.world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.0
    render = scene.render
    render.engine = "CYCLES"
    render.resolution_x = render.resolution_y = RESOLUTION
    render.resolution_percentage = 100
    render.film_transparent = True
    render.image_settings.file_format = "OPEN_EXR"
    cycles = scene.cycles
    cycles.samples = 4
    cycles.use_adaptive_sampling = False
    cycles.use_denoising = False
    cycles.volume_bounces = 0
    cycles.volume_biased = True
    expected = 1.0 - math.exp(-SIGMA_PER_M * 2 * DEPTH * VOXEL_M)

    shifts = separation.boundary_shifts([a_lo, b_lo], [a_hi, b_hi], [VOXEL_M, VOXEL_M])
    assert shifts[0] != shifts[1]
    for obj, shift in zip((a, b), shifts):
        obj.location = (shift,) * 3
    shifted = _alpha(scene, tmp_path / "shifted.exr")
    assert shifted.mean() == pytest.approx(expected, rel=0.01), (shifted.min(), shifted.max())
    assert shifted.min() == pytest.approx(expected, rel=0.02)
