"""The aerial-perspective card scene, shared by tests/test_aerial_blender.py and
bench/aerial_cycles.py: grey Lambertian cards 0.5, 2, 8 and 20 km from a camera 30 m up,
each about 4° across and facing it, lit by the add-on's baked sun and sky (aerosol ×1.5,
the default scene's), the sun 120° to the right of the view.

Needs the add-on enabled (``addon_helpers.enable_addon``).
"""
import math

import bpy
import mathutils
import numpy as np

from addon_helpers import addon_module, reset_scene

CAMERA = np.array([0.0, 0.0, 30.0])
VIEW_AZIMUTH = 138.0
DISTANCES = (500.0, 2000.0, 8000.0, 20000.0)
CARD_ANGLE = 0.07          # card edge / distance: about 4° across


def direction(azimuth_deg, elevation_deg=0.0):
    """Unit vector at a compass azimuth (clockwise from +Y) and elevation, degrees."""
    a, e = math.radians(azimuth_deg), math.radians(elevation_deg)
    return np.array([math.sin(a) * math.cos(e), math.cos(a) * math.cos(e), math.sin(e)])


def card_scene(sun_elevation, width, height, samples, texture_width=256, seed=4):
    """(scene, the grey material, [(distance, card object)]) in an empty file, sky baked."""
    scene = reset_scene()
    settings = scene.skyaddon
    settings.sun_source = "MANUAL"
    settings.sun_elevation_deg = sun_elevation
    settings.sun_azimuth_deg = VIEW_AZIMUTH + 120.0      # from behind the camera, to the right
    settings.aerosol_density = 1.5
    settings.texture_size = "EXPLICIT"
    settings.texture_width = texture_width
    scene.render.engine = "CYCLES"
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    cycles = scene.cycles
    cycles.device = "CPU"
    cycles.samples = samples
    cycles.use_adaptive_sampling = False
    cycles.use_denoising = False
    cycles.volume_biased = True
    cycles.seed = seed
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    camera.data.clip_end = 1e6
    camera.matrix_world = mathutils.Matrix.LocRotScale(
        mathutils.Vector(CAMERA), mathutils.Vector(direction(VIEW_AZIMUTH, 1.5)).to_track_quat("-Z", "Y"), None)
    scene.collection.objects.link(camera)
    scene.camera = camera
    grey = bpy.data.materials.new("User Grey")
    bsdf = grey.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (0.5, 0.5, 0.5, 1.0)
    bsdf.inputs["Roughness"].default_value = 1.0
    bsdf.inputs["Specular IOR Level"].default_value = 0.0
    cards = []
    for distance, offset in zip(DISTANCES, (-12.0, -4.0, 4.0, 12.0)):
        towards = direction(VIEW_AZIMUTH + offset, 1.5)
        half = CARD_ANGLE * distance / 2
        mesh = bpy.data.meshes.new("Card")
        mesh.from_pydata([(-half, -half, 0), (half, -half, 0), (half, half, 0), (-half, half, 0)], [], [(0, 1, 2, 3)])
        mesh.materials.append(grey)
        card = bpy.data.objects.new(f"Card {distance:g} m", mesh)
        card.matrix_world = mathutils.Matrix.LocRotScale(
            mathutils.Vector(CAMERA + distance * towards), mathutils.Vector(towards).to_track_quat("-Z", "Y"), None)
        scene.collection.objects.link(card)
        cards.append((distance, card))
    addon_module("skyaddon.sky").bake_and_apply_sky(scene)
    scene.view_settings.view_transform = "Standard"
    return scene, grey, cards


def pixel_rays(scene):
    """Unit world directions (H, W, 3) through the pixel centres, row 0 at the top."""
    width, height = scene.render.resolution_x, scene.render.resolution_y
    camera = scene.camera
    top_right, bottom_right, bottom_left, top_left = [np.array(camera.matrix_world.to_3x3() @ v)
                                                      for v in camera.data.view_frame(scene=scene)]
    u = (np.arange(width) + 0.5) / width
    v = (np.arange(height) + 0.5) / height
    top = top_left[None] + (top_right - top_left)[None] * u[:, None]
    bottom = bottom_left[None] + (bottom_right - bottom_left)[None] * u[:, None]
    rays = top[None] + (bottom - top)[None] * v[:, None, None]
    return rays / np.linalg.norm(rays, axis=-1, keepdims=True)


def card_pixels(rays, distance, card, margin=0.35):
    """Mask of a card's inner pixels (``margin`` of its half-size around the centre) and each
    pixel's distance to the card's plane (m)."""
    normal = np.array(card.matrix_world.to_3x3().col[2])             # toward the camera (local +Z)
    centre = np.array(card.matrix_world.translation)
    facing = rays @ -normal
    t = ((centre - CAMERA) @ -normal) / np.maximum(facing, 1e-9)
    local = CAMERA + t[..., None] * rays - centre
    axes = np.array(card.matrix_world.to_3x3())
    size = CARD_ANGLE * distance
    inside = (np.abs(local @ axes[:, 0]) < margin * size) & (np.abs(local @ axes[:, 1]) < margin * size) & (facing > 0)
    return inside, t
