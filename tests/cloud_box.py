"""A box of cloud lit by one sun in a black world, and its single-scattering radiance.

Shared by tests/test_cloud_closures.py and bench/cloud_closures.py.  A density grid σt (m⁻¹)
of N³ voxels of VOXEL_M, uniform or log-normal about its mean, is written to a VDB, seen by an
orthographic camera along +y, lit by a sun lamp of irradiance E = 1 W·m⁻² at SUN_ELEVATION_DEG
and an azimuth, with nothing else in the world.  With 0 volume bounces Cycles renders single
scattering only, whose radiance is the first-order solution of the radiative transfer equation
(Chandrasekhar 1960, "Radiative Transfer", ch. 1, eq. 14 with the source term of one
scattering):

    L = ∫ σs(x) · p(cos θ) · E · T_sun(x) · T_cam(x) ds,   T = exp(−∫ σt dl),

with cos θ = ω_sun · ω_view (the ray's direction), σs = ϖ·σt and p the medium's phase
function.  :func:`single_scattering` integrates it on the grid with trilinear interpolation
(Cycles' "Linear" volume interpolation) and returns it and the camera opacity 1 − T_cam per
pixel, averaged over 3×3 rays; the frame sums are what the renders are compared by (sums over
the frame do not depend on Cycles' pixel filter).
"""
import dataclasses
import math
import os

import numpy as np

N = 40
VOXEL_M = 5.0
ORTHO_SCALE_M = 300.0
SUN_ELEVATION_DEG = 30.0


def henyey_greenstein(cos_theta, g):
    """Henyey & Greenstein (1941), Astrophys. J. 93, 70, eq. 5 (per steradian)."""
    return (1.0 - g * g) / (4.0 * math.pi * (1.0 + g * g - 2.0 * g * cos_theta) ** 1.5)


def mie_fit(cos_theta, diameter_um):
    """Cycles' Mie phase: the HG + Draine mixture of Jendersie & d'Eon (2023), "An Approximate
    Mie Scattering Function for Fog and Cloud Rendering", eqs. 7–10 (droplets ≥ 5 µm), with
    Draine (2003), Astrophys. J. 598, 1017, eq. 4."""
    d = diameter_um
    if d < 5.0:
        raise ValueError(f"diameter_um: {d} is below the fit's range (≥ 5 µm) used here")
    g_hg = math.exp(-0.0990567 / (d - 1.67154))
    g_d = math.exp(-2.20679 / (d + 3.91029) - 0.428934)
    alpha = math.exp(3.62489 - 8.29288 / (d + 5.52825))
    w = math.exp(-0.599085 / (d - 0.641583) - 0.665888)
    draine = ((1.0 - g_d ** 2) * (1.0 + alpha * cos_theta ** 2)
              / ((1.0 + alpha * (1.0 + 2.0 * g_d ** 2) / 3.0) * 4.0 * math.pi
                 * (1.0 + g_d ** 2 - 2.0 * g_d * cos_theta) ** 1.5))
    return (1.0 - w) * henyey_greenstein(cos_theta, g_hg) + w * draine


def density(mean_per_m, log_sigma=0.0, seed=1):
    """The N³ grid (padded by 2 empty voxels a side), uniform or log-normal with the given
    mean (m⁻¹) and log standard deviation."""
    grid = np.zeros((N + 4,) * 3, np.float32)
    values = np.full((N,) * 3, mean_per_m)
    if log_sigma > 0.0:
        values = values * np.random.default_rng(seed).lognormal(0.0, log_sigma, values.shape) \
            / math.exp(log_sigma ** 2 / 2.0)
    grid[2:-2, 2:-2, 2:-2] = values
    return grid


def origin_index():
    """The grid's first voxel index (so the box is centred on the world origin)."""
    return -(N // 2) - 2


def sun_direction(azimuth_deg):
    """Unit vector towards the sun (x east, y north, z up)."""
    el, az = math.radians(SUN_ELEVATION_DEG), math.radians(azimuth_deg)
    return np.array([math.cos(el) * math.sin(az), math.cos(el) * math.cos(az), math.sin(el)])


def build_scene(bpy, scene, grid, folder, resolution, azimuth_deg):
    """The box's Volume object (material left empty), the sun, the black world and the
    orthographic camera in ``scene``; returns the Volume object."""
    import mathutils
    from kernels.clouds import vdb_io
    vdb = vdb_io.new_density_grid(VOXEL_M)
    vdb.copyFromArray(grid, ijk=(origin_index(),) * 3)
    path = os.path.join(str(folder), "box.vdb")
    vdb_io.write_atomic(path, [vdb])
    box = bpy.data.objects.new("Box", bpy.data.volumes.new("Box"))
    box.data.filepath = path
    scene.collection.objects.link(box)
    box.data.materials.append(bpy.data.materials.new("Box"))
    world = bpy.data.worlds.new("Black")
    scene.world = world
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.0
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.data.energy = 1.0
    sun.data.angle = 0.0
    sun.rotation_euler = mathutils.Vector(tuple(-sun_direction(azimuth_deg))).to_track_quat("-Z", "Y").to_euler()
    scene.collection.objects.link(sun)
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    camera.data.type = "ORTHO"
    camera.data.ortho_scale = ORTHO_SCALE_M
    camera.data.clip_end = 1e4
    camera.location = (0.0, -1000.0, 0.0)
    camera.rotation_euler = (math.pi / 2.0, 0.0, 0.0)   # looking along +y
    scene.collection.objects.link(camera)
    scene.camera = camera
    render = scene.render
    render.engine = "CYCLES"
    render.resolution_x = render.resolution_y = resolution
    render.resolution_percentage = 100
    render.film_transparent = True            # alpha = 1 − T_cam
    render.image_settings.file_format = "OPEN_EXR"
    scene.view_settings.view_transform = "Standard"
    cycles = scene.cycles
    cycles.use_adaptive_sampling = False
    cycles.use_denoising = False
    cycles.sample_clamp_direct = cycles.sample_clamp_indirect = 0.0
    cycles.volume_step_rate = 1.0
    return box


def box_material(box, materials, layout, phase, medium):
    """Empty the box's material and give it the add-on's cloud closures; returns (node tree,
    Material Output node, the density grid's socket).

    ``materials`` is the add-on's skyaddon.clouds.materials module.  ``layout`` "plain" links
    its ``_cloud_shader`` (Volume Scatter + Volume Absorption with the Mie phase, a Principled
    Volume with HG), "coefficients" its ``_coefficients_shader`` (one Volume Coefficients
    closure), to the output; any other layout leaves the output unlinked for the caller."""
    tree = box.data.materials[0].node_tree
    tree.nodes.clear()
    output = tree.nodes.new("ShaderNodeOutputMaterial")
    grid = tree.nodes.new("ShaderNodeAttribute")
    grid.attribute_type = "GEOMETRY"
    grid.attribute_name = materials.DENSITY_GRID
    density = grid.outputs["Fac"]
    shader = None
    if layout == "plain":
        shader = materials._cloud_shader(tree, density, medium, phase, False, (0, 0, 0), 0.0)
    elif layout == "coefficients":
        shader = materials._coefficients_shader(tree, density, medium, phase, False, (0, 0, 0), 0.0, None, None)
    if shader is not None:
        tree.links.new(shader, output.inputs["Volume"])
    return tree, output, density


def medium_of(cloud_medium, albedo, diameter_um, g):
    """A copy of the kernel's CloudMedium with the test's albedo, droplet size and HG g."""
    return dataclasses.replace(cloud_medium, albedo=albedo, droplet_diameter_um=diameter_um, phase_g=g)


def single_scattering(grid, resolution, azimuth_deg, albedo, phase_value, supersample=3, steps_per_voxel=4):
    """(radiance W·m⁻²·sr⁻¹, opacity 1 − T_cam) per pixel, rows top-down, for a sun of
    1 W·m⁻²; ``phase_value`` is p(cos θ) for this view and sun (per steradian); midpoint
    rule, ``steps_per_voxel`` steps a voxel along both rays."""
    from scipy.ndimage import map_coordinates
    sigma = grid.astype(np.float64)
    light = sun_direction(azimuth_deg)

    def sample(points):
        index = (points / VOXEL_M - origin_index()).reshape(-1, 3).T
        return map_coordinates(sigma, index, order=1, mode="constant").reshape(points.shape[:-1])

    half = ORTHO_SCALE_M / 2.0
    u = ((np.arange(resolution * supersample) + 0.5) / (resolution * supersample) - 0.5) * ORTHO_SCALE_M
    x, z = np.meshgrid(u, -u)
    ds = VOXEL_M / steps_per_voxel
    tau_camera = np.zeros(x.shape)
    radiance = np.zeros(x.shape)
    for y in np.arange(-half, half, ds) + ds / 2.0:
        points = np.stack([x, np.full_like(x, y), z], -1)
        s = sample(points)
        tau_sun = np.zeros(x.shape)
        for k in range(int(1.8 * half / ds)):
            tau_sun += sample(points + light * (k + 0.5) * ds) * ds
        radiance += albedo * s * np.exp(-tau_camera - 0.5 * s * ds) * np.exp(-tau_sun) * ds
        tau_camera += s * ds
    shape = (resolution, supersample, resolution, supersample)
    return (phase_value * radiance.reshape(shape).mean(axis=(1, 3)),
            (1.0 - np.exp(-tau_camera)).reshape(shape).mean(axis=(1, 3)))


def cos_theta(azimuth_deg):
    """cos θ between the sun and the camera's view direction (+y)."""
    return float(sun_direction(azimuth_deg)[1])
