"""The ray-marching step cap (Cycles' Max Steps) that the scene's volumes need.

With biased ray marching Cycles steps through each volume segment (the stretch of a ray
between two surface or volume-boundary hits) at the object's step size, and when a segment
would take more than ``volume_max_steps`` steps it stretches the step to fit that many
(Blender source, intern/cycles/kernel/integrator/volume_shader.h, ``volume_step_init``).  A
segment inside a volume is at most as long as that volume's bounding box is across, so no
segment needs more than

    N = max over volumes of (box diagonal + padding) / step

steps, where the step is the one Cycles computes (intern/cycles/scene/object.cpp,
``Object::compute_volume_step_size``): the volume's own step size or else its smallest
voxel edge in world space (1/10 of the mean box edge for a procedural mesh volume), times
the smallest step rate of its volume materials, times the scene's step rate.  The padding
is ``kernels.clouds.separation.PAD_VOXELS`` voxels on every side (Cycles' volume mesh wraps
the active voxels with a margin; tests/test_volume_steps.py renders a box along its diagonal
bit-identical to the largest cap).

Capping at N changes no segment that lies inside a volume.  Measured on the cumulus-field
preview (docs/BENCHMARKS.md, "Cloud fields"), with its volumes still on shared boundary
planes: its largest N is 132, and caps of 128, 256 and 1024 (Cycles' default) render the same
image, but the cap of 1024 cost 50 % more render time than 128, and 2048 twice as much: some
segments ran far outside every cloud and were marched to the cap whatever it was.  The bake
now shifts the volumes off each other's planes (``kernels.clouds.separation``), which removed
those segments there; the cap bounds the cost of any left (a user's own volumes).  A world
volume has no box (its segments run to infinity), so a scene with one keeps Cycles' default.

Imports ``bpy``, ``mathutils`` and ``kernels.clouds.separation`` (the padding).
"""
import math

import bpy
import mathutils

from ...kernels.clouds.separation import PAD_VOXELS

CYCLES_DEFAULT = 1024
"""Cycles' own ``volume_max_steps``, kept where no bound can be computed (a world volume)."""
MARGIN = 1.1
"""Safety factor on the computed bound."""
MIN_STEPS = 16
MAX_STEPS = 65536
"""Cycles' range for ``volume_max_steps``."""


def _has_volume_shader(material):
    tree = material.node_tree if material is not None else None
    if tree is None:
        return False
    return any(link.to_node.bl_idname == "ShaderNodeOutputMaterial" and link.to_socket.name == "Volume"
               for link in tree.links)


def _world_has_volume(scene):
    world = scene.world
    tree = world.node_tree if world is not None else None
    return tree is not None and any(link.to_node.bl_idname == "ShaderNodeOutputWorld"
                                    and link.to_socket.name == "Volume" for link in tree.links)


def _box(obj, matrix):
    """World-space axis-aligned box (min, max) of ``obj``'s bounding box under ``matrix``."""
    corners = [matrix @ mathutils.Vector(c) for c in obj.bound_box]
    low = mathutils.Vector([min(c[i] for c in corners) for i in range(3)])
    high = mathutils.Vector([max(c[i] for c in corners) for i in range(3)])
    return low, high


def _material_rate(obj):
    rates = [slot.material.cycles.volume_step_rate for slot in obj.material_slots
             if _has_volume_shader(slot.material)]
    return min(rates) if rates else None


def _volume_step_and_voxel(obj, matrix, low, high):
    """(step before the rates, voxel edge) in metres for a Volume or mesh object, as Cycles
    computes them; (None, None) for an object Cycles renders as no volume."""
    if obj.type == "VOLUME":
        data = obj.data
        try:
            data.grids.load()
        except RuntimeError:
            return None, None
        if not len(data.grids):
            return None, None
        voxel = math.inf
        for grid in data.grids:
            m = matrix @ grid.matrix_object
            voxel = min(voxel, *(m.col[i].xyz.length for i in range(3)))
        if not math.isfinite(voxel) or voxel <= 0.0:
            return None, None
        step = data.render.step_size
        if step > 0.0 and data.render.space == "OBJECT":
            step *= min(matrix.col[i].xyz.length for i in range(3))
        return (step if step > 0.0 else voxel), voxel
    size = high - low
    mean_edge = (size.x + size.y + size.z) / 3.0
    return (0.1 * mean_edge, 0.0) if mean_edge > 0.0 else (None, None)


def volume_steps_needed(scene):
    """The most steps a volume segment of ``scene`` can need (module docstring), or None when
    the scene has a world volume; 0 when it has no volume."""
    if _world_has_volume(scene):
        return None
    scene_rate = scene.cycles.volume_step_rate
    placed = [(obj, obj.matrix_world) for obj in scene.objects]
    depsgraph = bpy.context.evaluated_depsgraph_get() if bpy.context.scene == scene else None
    if depsgraph is not None:
        placed += [(inst.object.original, inst.matrix_world.copy()) for inst in depsgraph.object_instances
                   if inst.is_instance]
    needed = 0.0
    for obj, matrix in placed:
        if obj.type not in ("VOLUME", "MESH"):
            continue
        rate = _material_rate(obj)
        if rate is None and obj.type == "VOLUME":
            rate = 1.0          # a Volume object without a material renders with Cycles' default
        if rate is None:
            continue
        low, high = _box(obj, matrix)
        step, voxel = _volume_step_and_voxel(obj, matrix, low, high)
        if step is None:
            continue
        length = (high - low).length + 2.0 * math.sqrt(3.0) * PAD_VOXELS * voxel
        needed = max(needed, length / (step * rate * scene_rate))
    return needed


RECORD_KEY = "skyaddon_volume_max_steps"
"""The scene's custom property holding the cap this module last wrote."""


def apply_volume_max_steps(scene, *, only_if_ours=False):
    """Set ``scene.cycles.volume_max_steps`` to what the scene's volumes need (module
    docstring); returns the value set.  ``only_if_ours`` (after a bake) leaves a cap the
    artist set by hand, one that is not the last this function wrote, and returns None."""
    if only_if_ours and scene.cycles.volume_max_steps != scene.get(RECORD_KEY, CYCLES_DEFAULT):
        return None
    needed = volume_steps_needed(scene)
    if needed is None:
        steps = CYCLES_DEFAULT
    else:
        steps = min(MAX_STEPS, max(MIN_STEPS, math.ceil(MARGIN * needed)))
    if scene.cycles.volume_max_steps != steps:
        scene.cycles.volume_max_steps = steps
    scene[RECORD_KEY] = steps
    return steps
