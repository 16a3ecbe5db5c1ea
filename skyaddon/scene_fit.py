"""What the scene's camera can resolve: the inputs of ``kernels.scene_needs`` read from Blender.

* :func:`horizontal_fov_rad` — the scene camera's horizontal field of view (perspective
  cameras only; None for orthographic and panoramic ones, whose pixels the kernel's
  pinhole criterion does not describe);
* :func:`render_width_px` — the render width after the resolution percentage;
* :func:`auto_sky_texture_size` — ``kernels.scene_needs.sky_texture_size`` capped by the
  quality level's texture width (the quality level bounds bake time and memory; the
  camera only ever lowers it);
* :func:`auto_cloud_voxel_size_m` — ``kernels.scene_needs.cloud_voxel_size_m`` for a cloud
  of world-space elements, from its extent and its nearest point's distance to the camera.
"""
import math

import numpy as np


def horizontal_fov_rad(scene):
    """Horizontal field of view (rad) of ``scene.camera``, or None when there is no
    perspective camera.

    Blender fits the sensor to the wider image side when ``sensor_fit`` is AUTO, to the
    width for HORIZONTAL and to the height for VERTICAL (``Camera.sensor_fit``); the
    horizontal angle follows from the pinhole tan(fov_x/2) = (W/H)·tan(fov_y/2) when the
    sensor spans the height.
    """
    camera = scene.camera
    if camera is None or camera.type != "CAMERA" or camera.data.type != "PERSP":
        return None
    data = camera.data
    render = scene.render
    width = render.resolution_x * render.pixel_aspect_x
    height = render.resolution_y * render.pixel_aspect_y
    fit = data.sensor_fit
    if fit == "AUTO":
        fit = "HORIZONTAL" if width >= height else "VERTICAL"
    if fit == "HORIZONTAL":
        sensor = data.sensor_width
        return 2.0 * math.atan(sensor / (2.0 * data.lens))
    sensor = data.sensor_height if data.sensor_fit == "VERTICAL" else data.sensor_width
    half_vertical = math.atan(sensor / (2.0 * data.lens))
    return 2.0 * math.atan(math.tan(half_vertical) * width / height)


def render_width_px(scene):
    """Rendered width in pixels (resolution × percentage), at least 1."""
    render = scene.render
    return max(1, int(render.resolution_x * render.resolution_percentage // 100))


def auto_sky_texture_size(scene, cap_width):
    """(width, height) of the sky texture for "Auto": the camera's need, at most ``cap_width``.

    Without a perspective camera the cap itself (the quality level's width).
    """
    from ..kernels import scene_needs
    cap = int(cap_width)
    fov = horizontal_fov_rad(scene)
    if fov is None:
        return cap, cap // 2
    width, height = scene_needs.sky_texture_size(
        fov, render_width_px(scene), max_width=cap,
        min_width=min(scene_needs.SKY_TEXTURE_MIN_WIDTH, cap))
    return width, height


def element_bounds_m(elements):
    """(min xyz, max xyz) in metres enclosing kernel MetaElements (a conservative box:
    each element's centre ± its radius plus its half-sizes, scaled for ellipsoids)."""
    lows, highs = [], []
    for element in elements:
        centre = np.asarray(element.center_m, dtype=float)
        size = np.abs(np.asarray(element.size_m, dtype=float))
        if element.kind == "ELLIPSOID":
            reach = element.radius_m * max(1.0, float(size.max()))
        elif element.kind == "BALL":
            reach = element.radius_m
        else:
            reach = element.radius_m + float(np.linalg.norm(size))
        lows.append(centre - reach)
        highs.append(centre + reach)
    return np.min(lows, axis=0), np.max(highs, axis=0)


def auto_cloud_voxel_size_m(scene, elements):
    """Voxel edge (m) for a cloud of world-space ``elements`` seen by the scene camera.

    None when there is no perspective camera (the cloud's explicit voxel size is used).
    The distance is from the camera to the nearest point of the cloud's box (0 inside it).
    """
    from ..kernels import scene_needs
    fov = horizontal_fov_rad(scene)
    if fov is None:
        return None
    low, high = element_bounds_m(elements)
    extent = float(np.max(high - low))
    eye = np.asarray(scene.camera.matrix_world.translation, dtype=float)
    nearest = np.clip(eye, low, high)
    distance = float(np.linalg.norm(nearest - eye))
    return scene_needs.cloud_voxel_size_m(extent, distance, fov, render_width_px(scene))
