"""Side by side with Blender 5.0's own Single Scattering sky (the blender-single-scattering preset).

Cycles renders a Sky Texture (SINGLE_SCATTERING, densities 1, altitude 1 m, no sun disc)
through a 120° camera looking up; every pixel's luminance is compared with our
spectral_radiance of the same direction.  Same published parameters, same physics: the
zenith must agree to 2 % and the median pixel to 2 % (measured 0.1–1.4 %), every pixel to 12 % (Blender bakes the aerosol
phase into its 512×256 texture, which rounds off the forward peak near the sun, while we
apply it exactly; that is the only sizeable difference).  It also pins the sun-rotation
convention: Blender's sun_rotation r puts the sun where our sun_direction(elevation, r) does.
"""
import math

import numpy as np
import pytest

from kernels import atmosphere, colour_space, sky

pytestmark = [pytest.mark.blender, pytest.mark.render]

SIZE = 15
FOV_DEG = 120.0
REC709_LUMINANCE = np.array([0.2126, 0.7152, 0.0722])


def _render_blender_sky(tmp_path, elevation_deg, rotation_deg):
    import bpy
    from mathutils import Vector

    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 1
    scene.cycles.use_denoising = False
    scene.cycles.filter_width = 0.01  # point-sample each pixel centre
    scene.render.resolution_x = scene.render.resolution_y = SIZE
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.render.filepath = str(tmp_path / "blender_sky.exr")
    world = bpy.data.worlds.new("sky")
    scene.world = world
    world.cycles.sampling_method = "NONE"
    nodes = world.node_tree.nodes
    texture = nodes.new("ShaderNodeTexSky")
    texture.sky_type = "SINGLE_SCATTERING"
    texture.sun_disc = False
    texture.sun_intensity = 1.0
    texture.sun_elevation = math.radians(elevation_deg)
    texture.sun_rotation = math.radians(rotation_deg)
    texture.altitude = 1.0  # Blender clamps to [1, 59 999] m
    texture.air_density = texture.aerosol_density = texture.ozone_density = 1.0
    world.node_tree.links.new(texture.outputs["Color"], nodes["Background"].inputs["Color"])
    camera_data = bpy.data.cameras.new("camera")
    camera_data.angle = math.radians(FOV_DEG)
    camera = bpy.data.objects.new("camera", camera_data)
    scene.collection.objects.link(camera)
    camera.rotation_mode = "QUATERNION"
    camera.rotation_quaternion = Vector((0.0, 0.0, 1.0)).to_track_quat("-Z", "Y")
    scene.camera = camera
    bpy.ops.render.render(write_still=True)
    bpy.utils.expose_bundled_modules()
    import OpenImageIO as oiio

    pixels = oiio.ImageBuf(str(tmp_path / "blender_sky.exr")).get_pixels(oiio.FLOAT)[:, :, :3]
    rotation = np.array(camera.matrix_world.to_3x3())
    focal = (SIZE / 2) / math.tan(math.radians(FOV_DEG) / 2)
    rows, cols = np.indices((SIZE, SIZE))
    local = np.stack([(cols + 0.5 - SIZE / 2) / focal, (SIZE / 2 - rows - 0.5) / focal,
                      -np.ones((SIZE, SIZE))], axis=-1)
    local /= np.linalg.norm(local, axis=-1, keepdims=True)
    return pixels.reshape(-1, 3) @ REC709_LUMINANCE, (local @ rotation.T).reshape(-1, 3)


@pytest.mark.parametrize("elevation, rotation", [(30.0, 0.0), (10.0, 90.0), (3.0, 200.0)])
def test_blender_preset_matches_blenders_single_scattering_sky(tmp_path, elevation, rotation):
    blender_luminance, directions = _render_blender_sky(tmp_path, elevation, rotation)
    model = atmosphere.load_preset("blender-single-scattering")
    wavelengths = np.linspace(360, 830, 48)
    ours = sky.spectral_radiance(model, wavelengths, directions, sky.sun_direction(elevation, rotation), 1.0,
                                 view_steps=128)
    our_luminance = colour_space.spectral_to_xyz(ours, wavelengths)[:, 1]
    ratio = blender_luminance / our_luminance
    zenith = (SIZE // 2) * SIZE + SIZE // 2
    # measured: 0.1–1.4 % (Blender's texture lookup near its pole depends slightly on the rotation)
    assert ratio[zenith] == pytest.approx(1.0, abs=0.02)
    assert np.median(ratio) == pytest.approx(1.0, abs=0.02)
    # every pixel within 12 % (the largest gaps are next to the sun, see the module docstring)
    assert np.all(np.abs(ratio - 1.0) < 0.12), (ratio.min(), ratio.max())
