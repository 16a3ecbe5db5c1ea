"""Cloud proxies: the metaball objects the artist places and edits, and their elements in
world space as the kernels' :class:`~kernels.clouds.MetaElement` (metres).

* :func:`add_cloud` lays a cloud preset's elements out as a Metaball object in the
  "Clouds" collection, its origin at the centre of the cloud base (the presets' origin);
  :func:`add_cloud_from_description` does the same for given elements (a field's cloud);
* :func:`cloud_proxies`, :func:`world_elements`, :func:`cloud_description` read them back.
"""
import dataclasses

import bpy
import mathutils

from ...kernels import clouds as cloud_kernel
from ...kernels import common
from .. import properties, ranges

COLLECTION_NAME = "Clouds"
COLLECTION_ROLE = "clouds"


def _clouds_collection(scene):
    """The add-on's "Clouds" collection, created and linked into ``scene`` when missing."""
    collection = properties.find_role(bpy.data.collections, COLLECTION_ROLE)
    if collection is None:
        collection = bpy.data.collections.new(COLLECTION_NAME)
        collection[properties.ROLE_KEY] = COLLECTION_ROLE
    if collection not in scene.collection.children_recursive:
        scene.collection.children.link(collection)
    return collection


def _update_matrices(context_or_scene, scene):
    """Bring ``matrix_world`` up to date: it is only recomputed when the depsgraph is
    evaluated, so a cloud moved by a script would otherwise bake at its old place."""
    view_layer = getattr(context_or_scene, "view_layer", None)
    if view_layer is None or getattr(context_or_scene, "scene", None) != scene:
        view_layer = scene.view_layers[0] if scene.view_layers else None
    if view_layer is not None:
        view_layer.update()


def cloud_proxies(scene):
    """The scene's cloud metaballs (flagged ``skyaddon_cloud.is_cloud``), by name."""
    return sorted((obj for obj in scene.objects
                   if obj.type == "META" and obj.skyaddon_cloud.is_cloud),
                  key=lambda obj: obj.name)


def add_cloud(context_or_scene, preset=properties.DEFAULT_CLOUD_PRESET,
              location_m=(0.0, 0.0, 1500.0), size_m=800.0, seed=0, voxel_size_m=None,
              name="Cloud"):
    """A new cloud proxy: a Metaball object whose elements come from ``preset``.

    ``location_m`` is the centre of the cloud base in metres, ``size_m`` the footprint
    width.  ``voxel_size_m`` None takes the scene's Voxel Size and Auto Voxel Size; a
    number is an explicit size (auto off).  Returns the object (selected and active when
    a view layer exists).
    """
    scene, settings = properties.scene_settings(context_or_scene)
    available = cloud_kernel.list_cloud_presets()
    if preset not in available:
        raise ValueError(f"preset: unknown cloud preset {preset!r}; available: "
                         f"{', '.join(available)}")
    size_m = common.number(size_m, "size_m", 0.0, low_open=True)
    # No explicit size: the scene's defaults, Auto Voxel Size included (the Clouds panel).
    auto_voxels = voxel_size_m is None and settings.cloud_voxel_size_auto
    if voxel_size_m is None:
        voxel_size_m = settings.cloud_voxel_size_m
    voxel_size_m = ranges.check("voxel_size_m", voxel_size_m)
    seed = ranges.check("seed", seed)
    location = mathutils.Vector(location_m)
    description = cloud_kernel.load_cloud_preset(preset).placed(center_m=tuple(location),
                                                          size_m=size_m)
    return _proxy(context_or_scene, scene, description, preset, location, size_m, seed, voxel_size_m,
                  auto_voxels, name)


def add_cloud_from_description(context_or_scene, description, *, preset, location_m, size_m, seed,
                               name="Cloud"):
    """A cloud proxy holding ``description``'s world-space elements (a cloud of a field made
    editable): an ordinary proxy of ``preset`` (its noise and medium then come from the
    preset at ``size_m``, as for Add Cloud) whose origin is ``location_m``, the centre of the
    cloud's base; the scene's voxel settings."""
    scene, settings = properties.scene_settings(context_or_scene)
    if preset not in cloud_kernel.list_cloud_presets():
        raise ValueError(f"preset: unknown cloud preset {preset!r}")
    size_m = common.number(size_m, "size_m", 0.0, low_open=True)
    seed = ranges.check("seed", seed)
    voxel_size_m = ranges.check("voxel_size_m", settings.cloud_voxel_size_m)
    return _proxy(context_or_scene, scene, description, preset, mathutils.Vector(location_m), size_m, seed,
                  voxel_size_m, settings.cloud_voxel_size_auto, name)


def _proxy(context_or_scene, scene, description, preset, location, size_m, seed, voxel_size_m, auto_voxels, name):
    """The metaball object of ``description`` (world elements), origin at ``location``."""
    name = _unique_family_name(name)
    mball = bpy.data.metaballs.new(name)
    # Tessellate coarsely: the metaball is only a proxy, Cycles renders the baked volume.
    mball.resolution = size_m / 24.0
    mball.render_resolution = size_m / 24.0
    mball.threshold = description.threshold
    for element in description.elements:
        meta = mball.elements.new(type=element.kind)
        meta.co = mathutils.Vector(element.center_m) - location
        meta.radius = element.radius_m
        meta.rotation = mathutils.Quaternion(element.rotation_wxyz)
        meta.size_x, meta.size_y, meta.size_z = element.size_m
        meta.stiffness = element.stiffness
        meta.use_negative = element.negative
    obj = bpy.data.objects.new(name, mball)
    obj.location = location
    obj.hide_render = True
    _clouds_collection(scene).objects.link(obj)
    cloud = obj.skyaddon_cloud
    cloud.is_cloud = True
    cloud.preset = preset
    cloud.seed = int(seed)
    cloud.voxel_size_m = voxel_size_m
    cloud.voxel_size_auto = auto_voxels
    cloud.size_m = size_m
    view_layer = getattr(context_or_scene, "view_layer", None) or scene.view_layers[0]
    try:
        for other in view_layer.objects.selected:
            other.select_set(False, view_layer=view_layer)
        obj.select_set(True, view_layer=view_layer)
        view_layer.objects.active = obj
    except RuntimeError:
        pass   # the object is excluded from this view layer; still a valid cloud
    return obj


def _unique_family_name(base):
    """"<base> 01", "<base> 02", ...: the first name no object or metaball uses.

    Blender merges every metaball object whose name shares the part before the last
    "." ("Cloud", "Cloud.001") into one surface drawn by the first of them, so each cloud
    gets its own family name; a numbered suffix with a space keeps them apart.
    """
    index = 1
    while True:
        name = f"{base} {index:02d}"
        family = (name + ".")
        taken = any(o.name == name or o.name.startswith(family) for o in bpy.data.objects) or \
            name in bpy.data.metaballs
        if not taken:
            return name
        index += 1


def element_to_world(obj_matrix, meta):
    """A kernel MetaElement in world space from a Blender MetaElement and its object matrix.

    The element's frame is object matrix × translation(co) × rotation; its scale part
    (s_x, s_y, s_z) is applied exactly where the primitive allows it: a BALL becomes an
    ELLIPSOID with stretch factors s, an ELLIPSOID's factors are multiplied by s, and the
    half-lengths of CAPSULE/PLANE/CUBE by s.  Their rounding radius can only scale
    uniformly, so it takes the geometric mean of s (exact for uniform scale).
    """
    frame = obj_matrix @ mathutils.Matrix.Translation(meta.co) @ \
        meta.rotation.to_matrix().to_4x4()
    translation, rotation, scale = frame.decompose()
    sx, sy, sz = (abs(v) for v in scale)
    mean_scale = (sx * sy * sz) ** (1.0 / 3.0)
    kind = meta.type
    radius = meta.radius
    size = (meta.size_x, meta.size_y, meta.size_z)
    uniform = max(sx, sy, sz) - min(sx, sy, sz) <= 1e-6 * max(sx, sy, sz)
    if kind == "BALL":
        if uniform:
            radius *= mean_scale
        else:
            kind, size = "ELLIPSOID", (sx, sy, sz)
    elif kind == "ELLIPSOID":
        size = (size[0] * sx, size[1] * sy, size[2] * sz)
    else:
        radius *= mean_scale
        size = (size[0] * sx, size[1] * sy, size[2] * sz)
    return cloud_kernel.MetaElement(kind, tuple(translation), radius,
                              rotation_wxyz=tuple(rotation), size_m=size,
                              stiffness=meta.stiffness, negative=meta.use_negative)


def world_elements(obj):
    """The proxy's metaball elements as kernel MetaElements in world space (metres)."""
    if obj.type != "META":
        raise ValueError(f"cloud: {obj.name!r} is not a metaball")
    matrix = obj.matrix_world.copy()
    elements = [element_to_world(matrix, meta) for meta in obj.data.elements
                if not meta.hide]
    if not elements:
        raise ValueError(f"cloud: {obj.name!r} has no visible metaball elements")
    return elements


def cloud_description(obj):
    """The kernel CloudDescription of a proxy: its preset's noise and medium (scaled to the
    cloud's size), its own world-space elements and the metaball's threshold."""
    cloud = obj.skyaddon_cloud
    available = cloud_kernel.list_cloud_presets()
    if cloud.preset not in available:
        raise ValueError(f"preset: {obj.name!r} uses unknown cloud preset {cloud.preset!r}; "
                         f"available: {', '.join(available)}")
    # Noise wavelengths follow the cloud's size: the size it was added with times the
    # object's mean scale (what the artist did to it since).
    scale = obj.matrix_world.to_scale()
    size_m = cloud.size_m * (abs(scale.x * scale.y * scale.z) ** (1.0 / 3.0))
    base = cloud_kernel.load_cloud_preset(cloud.preset).placed(
        center_m=tuple(obj.matrix_world.translation), size_m=size_m)
    medium = dataclasses.replace(
        base.medium, sigma_t_max_per_m=base.medium.sigma_t_max_per_m * cloud.density_scale)
    return dataclasses.replace(base, elements=tuple(world_elements(obj)), medium=medium,
                               threshold=obj.data.threshold, name=obj.name)
