"""Aerial perspective for one scene: decide, build the camera table, haze surfaces in the
compositor and clouds in their own materials.

Method (chosen by measurement, docs/TRADEOFFS_CYCLES.md "Aerial perspective"): a surface at
distance d seen through the air is T(d)·L + L_in(d).  The compositor applies it per pixel
from the render passes — the surface's world position (Position), the background's share
(Environment) and the share of samples that hit a surface (1 − Mist, Mist linear over
10³⁰ m):  out = Env + T(d)·(Image − Env) + (1 − Mist)·L_in(d), with T and L_in the table's
lookup at the pixel's direction and distance (:func:`.nodes.haze`).  The sky (Env) is left
as baked; the add-on's clouds are volumes that write no position: their materials see each
point through the air in front of it (:mod:`..clouds.materials`), sample by sample, from a
slice of the table along the cloud's own azimuth (:func:`.nodes.haze_along`, three lookups
per ray-marching step instead of :func:`.nodes.haze`'s six; a cloud field's clouds share one
slice per 5° sector, and read the whole table until their first set-up).  No
material of the user's is touched.  Limitations: the distance is that of the pixel's first
sample (Cycles writes Position for sample 0 only), so an anti-aliased silhouette pixel uses
one depth for both sides; a surface seen through a cloud's edge gets the full haze of its
distance.

Animation: with *Sky Follows the Frame* a frame-change handler (:func:`on_frame_change`)
re-applies it after the sky's own handler, so each frame's air has that frame's sun; the
headless pipeline does the same per frame of a sweep or time-lapse.

Decision (model only what the scene needs): a grid of camera rays is cast into the scene
(``scene.ray_cast``; objects hidden in renders or from the camera are passed through) and
into the cloud volumes' boxes; the kernel's exact segment integral at the farthest visible
points gives their transmittance, luminance-weighted.  AUTO turns aerial perspective on
when 1 − T exceeds the tolerance; the numbers go in the returned decision (the pipeline's
report, ``scene_needs.aerial_perspective``).
"""
import collections
import math
import time

import bpy
import numpy as np

from ...kernels import colour_space, spectra
from ...kernels.sky import aerial as aerial_kernel
from ...kernels.sky import aerial_table
from .. import frame_handlers, properties, ranges, render_setup
from ..sky import baked_sky_record, sky_inputs
from ..sky.bake import multiple_scattering_cache_dir
from ..sky.inputs import build_model, multiple_scattering_setting
from . import nodes, state

PROBE_GRID = (48, 30)          # camera rays across the frame for the decision and the table's reach
PROBE_WORST = 16               # the farthest probe points evaluated with the exact integral
DISTANCE_MARGIN = 1.15         # the table reaches this much past the farthest point seen
MIN_TABLE_DISTANCE_M = 100.0
WAVELENGTH_COUNT = 32          # the sky bake's default spectral sampling
MAX_PASS_THROUGH = 16          # hidden objects a probe ray may pass before it gives up
CLOUD_VOLUME_ROLE = "cloud_volume"   # the add-on's cloud Volume objects (clouds.materials.VOLUME_ROLE)
FIELD_VOLUME_ROLE = "field_volume"   # a cloud field's Volume objects (clouds.materials.FIELD_VOLUME_ROLE)
HORIZON_STEPS = (5e-4, 1e-3, 1.5e-3, 2e-3, 3e-3, 5e-3, 1e-2)   # probes below the horizon, in frame heights
_TABLES = collections.OrderedDict()


def camera_position(scene):
    return np.array(scene.camera.matrix_world.translation, dtype=float)


def camera_altitude_m(scene):
    """The camera's altitude above the atmosphere's ground: the scene's z = 0 plane is at the
    observer altitude of the sky settings (``altitude_m``)."""
    return max(0.0, float(scene.skyaddon.altitude_m) + float(scene.camera.matrix_world.translation.z))


def probe_directions(scene, grid=PROBE_GRID):
    """Unit world directions (N, 3) across the camera's frame (the whole sphere for a panorama)."""
    camera = scene.camera
    if camera.data.type == "PANO":
        count = grid[0] * grid[1]
        index = np.arange(count) + 0.5
        z = 1.0 - 2.0 * index / count
        phi = math.pi * (3.0 - math.sqrt(5.0)) * index
        r = np.sqrt(1.0 - z * z)
        return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    rotation = camera.matrix_world.to_3x3()
    corners = [np.array(rotation @ v) for v in camera.data.view_frame(scene=scene)]
    top_right, bottom_right, bottom_left, top_left = corners
    u = (np.arange(grid[0]) + 0.5) / grid[0]
    v = (np.arange(grid[1]) + 0.5) / grid[1]
    top = top_left[None, :] + (top_right - top_left)[None, :] * u[:, None]
    bottom = bottom_left[None, :] + (bottom_right - bottom_left)[None, :] * u[:, None]
    points = top[None, :, :] + (bottom - top)[None, :, :] * v[:, None, None]
    points = points.reshape(-1, 3)
    # Just below the horizon the ground is farthest and changes fastest with elevation: a few
    # rays per column there (the frame's z is linear in v, so the horizon is at z = 0).
    drop = top[:, 2] - bottom[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        horizon = np.where(np.abs(drop) > 1e-12, top[:, 2] / drop, -1.0)
    extra = [top[j] + (bottom[j] - top[j]) * (horizon[j] + step * np.sign(drop[j]))
             for j in range(grid[0]) for step in HORIZON_STEPS if 0.0 < horizon[j] + step * np.sign(drop[j]) < 1.0]
    if extra:
        points = np.concatenate([points, np.array(extra)])
    return points / np.linalg.norm(points, axis=1, keepdims=True)


def _renders(obj):
    return not obj.hide_render and getattr(obj, "visible_camera", True)


def probe(scene, directions):
    """Per direction: the distance (m) to the first surface that renders (∞: none), and the
    entry and exit distances of the first cloud volume box on the ray (∞: none)."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    origin = camera_position(scene)
    far = float(scene.camera.data.clip_end)
    surface = np.full(len(directions), np.inf)
    for i, direction in enumerate(directions):
        start, travelled = origin.copy(), 0.0
        for _ in range(MAX_PASS_THROUGH):
            hit, location, _normal, _index, obj, _matrix = scene.ray_cast(
                depsgraph, tuple(start), tuple(direction), distance=far - travelled)
            if not hit:
                break
            step = float(np.dot(np.array(location) - start, direction))
            travelled += step
            if obj is None or _renders(obj.original if hasattr(obj, "original") else obj):
                surface[i] = travelled
                break
            start = np.array(location) + direction * max(1e-3, 1e-6 * travelled)
            travelled += max(1e-3, 1e-6 * travelled)
    near = np.full(len(directions), np.inf)
    exit_ = np.full(len(directions), np.inf)
    for obj in scene.objects:
        if obj.type != "VOLUME" or not _renders(obj):
            continue
        evaluated = obj.evaluated_get(depsgraph)
        corners = np.array([evaluated.matrix_world @ _vector(c) for c in evaluated.bound_box])
        low, high = corners.min(axis=0), corners.max(axis=0)
        if not np.all(high > low):
            continue
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (low[None, :] - origin[None, :]) / directions
            t2 = (high[None, :] - origin[None, :]) / directions
        entry = np.nanmax(np.minimum(t1, t2), axis=1)
        leave = np.nanmin(np.maximum(t1, t2), axis=1)
        hits = (leave >= np.maximum(entry, 0.0)) & (np.maximum(entry, 0.0) < surface)
        near = np.where(hits, np.minimum(near, np.maximum(entry, 0.0)), near)
        exit_ = np.where(hits, np.where(np.isfinite(exit_), np.maximum(exit_, leave), leave), exit_)
    return surface, near, exit_


def _vector(corner):
    from mathutils import Vector
    return Vector(corner)


def scene_atmosphere(scene):
    """(Atmosphere without the species the sky bake left out, sun direction, multiple-scattering
    setting) — the sky's own, so the air in front of the scene is the air of the sky."""
    inputs = sky_inputs(scene)
    model = build_model(inputs)
    record = baked_sky_record(scene)
    neglected = list((record or {}).get("neglected_species") or [])
    if neglected:
        model = model.with_density_multipliers({name: 0.0 for name in neglected})
    return model, np.asarray(inputs["sun_direction"], dtype=float), multiple_scattering_setting(inputs)


def _own_group(scene):
    group = scene.compositing_node_group
    return group is not None and group.get(properties.ROLE_KEY) == state.GROUP_ROLE


def decide(scene, mode=None):
    """The decision for ``scene`` (mode AUTO/ON/OFF, default the scene's): a JSON-ready dict
    with ``enabled``, the ``reason`` and the numbers it rests on."""
    settings = scene.skyaddon
    mode = ranges.check_aerial_mode(settings.aerial_perspective if mode is None else mode)
    tolerance = ranges.check("aerial_tolerance", settings.aerial_tolerance)
    decision = {"mode": mode, "tolerance": tolerance, "enabled": False, "method": "compositor"}
    if mode == "OFF":
        return dict(decision, reason="aerial perspective is set Off")
    if settings.sky_model != "PHYSICAL":
        return dict(decision, reason="the Preetham sky has no atmosphere to put in front of the scene")
    if scene.camera is None:
        return dict(decision, reason="the scene has no camera")
    if scene.compositing_node_group is not None and not _own_group(scene):
        return dict(decision, reason=f"the scene has its own compositor ({scene.compositing_node_group.name!r}), "
                                     "which aerial perspective would replace")
    directions = probe_directions(scene)
    surface, near, leave = probe(scene, directions)
    visible = np.minimum(surface, near)
    reach = np.concatenate([surface[np.isfinite(surface)], leave[np.isfinite(leave)]])
    decision["probe_rays"] = int(len(directions))
    if not np.any(np.isfinite(visible)):
        return dict(decision, reason="nothing but the sky is visible", farthest_m=None, haze=0.0)
    atmosphere, sun, multiple = scene_atmosphere(scene)
    order = np.argsort(np.where(np.isfinite(visible), visible, -1.0))[::-1][:PROBE_WORST]
    order = order[np.isfinite(visible[order])]
    wavelengths = spectra.default_wavelengths_nm(WAVELENGTH_COUNT)
    weights = colour_space.luminance_weights()
    # One march for the farthest rays at all their distances; each ray's own is the diagonal.
    result = aerial_kernel.aerial_perspective(atmosphere, wavelengths, (0.0, 0.0, camera_altitude_m(scene)),
                                              directions[order], visible[order], sun,
                                              multiple_scattering=multiple, cache_dir=multiple_scattering_cache_dir())
    rgb = result.transmittance_rgb[np.arange(order.size), np.arange(order.size)]      # (n, 3)
    luminance = rgb @ weights / weights.sum()
    worst_index = int(np.argmin(luminance))
    worst, worst_rgb = float(luminance[worst_index]), [float(c) for c in rgb[worst_index]]
    haze = 1.0 - worst
    decision.update(farthest_m=float(np.max(visible[np.isfinite(visible)])), haze=haze,
                    farthest_transmittance_rgb=worst_rgb,
                    table_distance_m=float(max(MIN_TABLE_DISTANCE_M, DISTANCE_MARGIN * reach.max())))
    if mode == "ON":
        return dict(decision, enabled=True, reason="aerial perspective is set On")
    if haze > tolerance:
        return dict(decision, enabled=True,
                    reason=f"the farthest visible geometry loses {100 * haze:.1f} % of its light to the air, "
                           f"more than the tolerance {100 * tolerance:g} %")
    return dict(decision, reason=f"the farthest visible geometry loses {100 * haze:.2f} % of its light to the air, "
                                 f"within the tolerance {100 * tolerance:g} %")


def camera_table(atmosphere, altitude_m, sun, distance_m, multiple):
    """The kernel's camera table (cached in memory for the last few cameras and suns)."""
    key = (atmosphere.cache_key(), round(altitude_m, 3), tuple(np.round(sun, 9)), round(distance_m, 1),
           repr(multiple))
    if key not in _TABLES:
        _TABLES[key] = aerial_table.camera_table(atmosphere, spectra.default_wavelengths_nm(WAVELENGTH_COUNT),
                                                 altitude_m, sun, distance_m, multiple_scattering=multiple,
                                                 cache_dir=multiple_scattering_cache_dir())
        while len(_TABLES) > 4:
            _TABLES.popitem(last=False)
    _TABLES.move_to_end(key)
    return _TABLES[key]


def _compositor_group(scene, atlas, phases, layout, camera_m):
    """The add-on's compositor group: out = Env + T·(Image − Env) + (1 − Mist)·L_in."""
    group = properties.find_role(bpy.data.node_groups, state.GROUP_ROLE)
    if group is None:
        group = bpy.data.node_groups.new("Aerial Perspective", "CompositorNodeTree")
        group[properties.ROLE_KEY] = state.GROUP_ROLE
        group.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
    group.nodes.clear()
    graph = nodes.Graph(group, nodes.compositor_texture)
    layers = group.nodes.new("CompositorNodeRLayers")
    layers.scene = scene
    outputs = layers.outputs
    surface_hit = graph.math("LESS_THAN", outputs["Depth"], 1e9)     # sample 0 met a surface
    transmittance, inscatter = nodes.haze(graph, outputs["Position"], camera_m, layout, atlas, phases,
                                          valid=surface_hit)
    background = outputs["Environment"]
    coverage = graph.math("SUBTRACT", 1.0, outputs["Mist"])
    seen = graph.vmath("MULTIPLY", transmittance, graph.vmath("SUBTRACT", outputs["Image"], background))
    result = graph.vmath("ADD", graph.vmath("ADD", background, seen), graph.vmath("SCALE", inscatter, scale=coverage))
    alpha = group.nodes.new("CompositorNodeSetAlpha")
    alpha.inputs["Type"].default_value = "Replace Alpha"
    graph.link(result, alpha.inputs["Image"])
    graph.link(outputs["Alpha"], alpha.inputs["Alpha"])
    output = group.nodes.new("NodeGroupOutput")
    graph.link(alpha.outputs["Image"], output.inputs[0])
    return group


def _cloud_slices(scene, table, camera_m):
    """A slice of the table along each cloud volume's azimuth (its box centre as seen from the
    camera), as an image named on the volume object; a field's clouds share the slice of
    their ``ranges.FIELD_SECTOR_DEG`` sector (a field's merged grids lie in one each).
    Returns the slices' layout."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    layout = None
    shared = {}
    step = math.radians(ranges.FIELD_SECTOR_DEG)
    for obj in scene.objects:
        role = obj.get(properties.ROLE_KEY)
        if obj.type != "VOLUME" or role not in (CLOUD_VOLUME_ROLE, FIELD_VOLUME_ROLE):
            continue
        evaluated = obj.evaluated_get(depsgraph)
        corners = np.array([evaluated.matrix_world @ _vector(c) for c in evaluated.bound_box])
        centre = 0.5 * (corners.min(axis=0) + corners.max(axis=0)) - np.asarray(camera_m)
        azimuth = math.atan2(centre[1], centre[0])
        if role == FIELD_VOLUME_ROLE:
            # The sector the bake merged it in (its box centre when it has none).
            sector_deg = obj.get("skyaddon_azimuth_deg")
            index = int(round(azimuth / step if sector_deg is None else sector_deg / ranges.FIELD_SECTOR_DEG))
            if index not in shared:
                pixels, layout = nodes.slice_pixels(table, index * step)
                name = f"Aerial Perspective field {index * ranges.FIELD_SECTOR_DEG:+.0f} deg"
                shared[index] = state.owned_image(state.SLICE_ROLE, name, pixels, owner=f"field slice {index}")
            obj[state.SLICE_KEY] = shared[index].name
            continue
        pixels, layout = nodes.slice_pixels(table, azimuth)
        image = state.owned_image(state.SLICE_ROLE, f"Aerial Perspective {obj.name}", pixels, owner=obj.name)
        obj[state.SLICE_KEY] = image.name
    return layout


def _summary(decision):
    if not decision["enabled"]:
        return f"Off: {decision['reason']}"
    far = decision.get("farthest_m") or 0.0
    return (f"On: {100 * decision.get('haze', 0.0):.0f} % haze at {far / 1000:.1f} km "
            f"(table to {decision.get('table_distance_m', 0.0) / 1000:.1f} km)")


def apply_aerial_perspective(scene, mode=None):
    """Decide and set up (or remove) aerial perspective on ``scene``; returns the decision.

    On: the camera table, its images, the compositor group (``render_setup.apply_compositing``)
    and hazed cloud materials.  Off: the add-on's compositor group is taken off the scene
    (another group is never touched) and the cloud materials are rebuilt plain.
    """
    started = time.perf_counter()
    decision = decide(scene, mode)
    if decision["enabled"]:
        atmosphere, sun, multiple = scene_atmosphere(scene)
        table = camera_table(atmosphere, camera_altitude_m(scene), sun, decision["table_distance_m"], multiple)
        pixels, layout = nodes.atlas_pixels(table)
        atlas = state.owned_image(state.ATLAS_ROLE, "Aerial Perspective Table", pixels)
        phases = state.owned_image(state.PHASE_ROLE, "Aerial Perspective Phases", nodes.phase_pixels(table.phases))
        camera = camera_position(scene)
        render_setup.apply_compositing(scene, lambda: _compositor_group(scene, atlas, phases, layout, camera))
        slice_layout = _cloud_slices(scene, table, camera)
        state.store(scene, layout, camera, slice_layout)
        decision["table"] = {"rows": layout["rows"], "columns": layout["columns"], "shells": layout["shells"],
                             "max_distance_m": layout["max_distance_m"],
                             "multiple_scattering": table.multiple_scattering}
    else:
        if _own_group(scene):
            render_setup.apply_compositing(scene, None)
        state.clear(scene)
    from ..clouds import apply_cloud_render_settings
    rebuilt = apply_cloud_render_settings(scene)
    decision["clouds_hazed"] = rebuilt if decision["enabled"] else 0
    decision["seconds"] = time.perf_counter() - started
    scene.skyaddon.aerial_state = _summary(decision)
    return decision


def _air_follows_the_frame(scene):
    """With *Sky Follows the Frame*, the air follows the frame's sun too (after the sky's own
    handler, which is registered first), once the scene's air has been set up."""
    settings = getattr(scene, "skyaddon", None)
    return (settings is not None and getattr(settings, "animate_sky", False)
            and bool(scene.get(state.STATE_KEY)))


on_frame_change = frame_handlers.frame_handler("aerial perspective", _air_follows_the_frame)(
    apply_aerial_perspective)


def register_handler():
    """Register :func:`on_frame_change`; return the action that removes it and forgets the tables."""
    return frame_handlers.register(on_frame_change, _TABLES.clear)
