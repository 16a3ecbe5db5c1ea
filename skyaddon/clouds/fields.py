"""Cloud fields in Blender: a region object (an empty or a plane) whose ``skyaddon_field``
settings generate a population of clouds (``kernels.clouds.population``), baked for the
scene's camera (``kernels.clouds.field_bake``) into Volume objects.

* :func:`add_cloud_field` tags a selected empty or mesh as a field's region, or adds an
  empty of the default region size at the 3D cursor;
* :func:`bake_and_apply_fields` (called by Bake Clouds and the pipeline) regenerates each
  field from its settings, bakes the clouds the camera sees at about one voxel per pixel
  (or an explicit voxel size), each cached by content hash in ``cache_dir("clouds")`` so a
  re-bake touches only the clouds that changed, and creates or updates one Volume object
  per cloud in the field's collection (:data:`BAKE_MODE`: per-cloud and merged grids render
  in the same time, docs/BENCHMARKS.md, "Cloud fields"), with one material per medium and
  aerial-perspective slice (ice gets its own Henyey–Greenstein phase, :mod:`.materials`); Volume objects of
  clouds no longer baked are removed;
* :func:`make_editable` turns one cloud of a field into an ordinary metaball proxy (as Add
  Cloud places), which the field then leaves out.

The region is the object's world-space box in x and y (an empty: its display size times its
scale; a mesh: its vertices); the clouds' altitudes come from their types.

Why one file: generation, the cached bake plan, the bake into Volume objects, the status and
Make Editable all read the same region object's settings and the same two caches.
"""
import hashlib
import json
import math
import os
import time

import bpy
import mathutils

from ...kernels import clouds as cloud_kernel
from ...kernels import artefacts, common
from ...kernels.clouds import CloudMedium, cloud_types, field_bake, population
from ...kernels.clouds.visibility import PinholeCamera
from .. import convert, paths, properties, quality, ranges
from ..aerial.state import cloud_haze
from .grids import check_grids_load
from .materials import FIELD_VOLUME_ROLE, _build_material, _sky_lighting, shared_field_material
from .proxies import _clouds_collection, _update_matrices, add_cloud_from_description

FIELD_COLLECTION_ROLE = "field_clouds"
BAKE_MODE = "per-cloud"
"""One Volume object per cloud.  Merged grids (one per voxel size and medium, or also per 5°
of azimuth) render in the same CPU time (within 2 %, bench/cloud_field.py; docs/BENCHMARKS.md,
"Cloud fields") but need 3× the bake memory and a merge after every change; per cloud, a
changed cloud is one new file and Make Editable removes exactly its grid.  The clouds still
share a material per medium and aerial-perspective slice (one per 5° of azimuth)."""

_GENERATED = {}
"""Generated fields by the JSON of their spec (generation takes seconds; panels redraw)."""


def cloud_fields(scene):
    """The scene's field region objects, by name."""
    return sorted((obj for obj in scene.objects if obj.skyaddon_field.is_field), key=lambda obj: obj.name)


def field_region(obj):
    """((centre x, y), (width, depth)) in metres of a field's region object."""
    matrix = obj.matrix_world
    if obj.type == "EMPTY":
        half = obj.empty_display_size
        corners = [matrix @ mathutils.Vector((sx * half, sy * half, 0.0)) for sx in (-1, 1) for sy in (-1, 1)]
    elif obj.type == "MESH" and len(obj.data.vertices):
        corners = [matrix @ v.co for v in obj.data.vertices]
    else:
        raise ValueError(f"region: {obj.name!r} must be an empty or a mesh with vertices, not {obj.type}")
    xs = [c.x for c in corners]
    ys = [c.y for c in corners]
    return ((0.5 * (min(xs) + max(xs)), 0.5 * (min(ys) + max(ys))), (max(xs) - min(xs), max(ys) - min(ys)))


def field_spec(obj):
    """The kernel FieldSpec of a region object (its settings and its box); errors name the field."""
    settings = obj.skyaddon_field
    center, size = field_region(obj)
    types = [(settings.cloud_type, 1.0)]
    if settings.second_type:
        types.append((settings.second_type, settings.second_weight))
    altitudes = ((settings.cloud_type, settings.base_altitude_m),) if settings.base_altitude_m > 0.0 else ()
    return population.FieldSpec(
        region_size_m=size, region_center_m=center, types=tuple(types), coverage=settings.coverage,
        size_min_m=settings.size_min_m or None, size_max_m=settings.size_max_m or None,
        size_exponent=settings.size_exponent, spacing=settings.spacing, clustering=settings.clustering,
        shear_tilt_deg=settings.shear_tilt_deg, shear_azimuth_deg=settings.shear_azimuth_deg,
        base_altitudes_m=altitudes, seed=settings.seed)


def generated_field(obj, progress=None):
    """The field of a region object (generated once per spec and process), less the clouds
    made editable."""
    spec = field_spec(obj)
    key = json.dumps(spec.to_dict(), sort_keys=True)
    if key not in _GENERATED:
        if progress is not None:
            progress(0.0, "generating the field")
        _GENERATED.clear()   # one field at a time is plenty; no unbounded cache
        _GENERATED[key] = population.generate_field(spec)
    field = _GENERATED[key]
    editable = _editable(obj)
    if editable:
        field = population.CloudField(spec=field.spec, summary=field.summary,
                                      clouds=tuple(c for c in field.clouds if c.name not in editable))
    return field


def _editable(obj):
    return {name for name in obj.skyaddon_field.editable_clouds.split(",") if name}


def add_cloud_field(context_or_scene, region_object=None, **settings):
    """Make ``region_object`` (an empty or a mesh) a cloud field, or add an empty of
    :data:`ranges.DEFAULT_FIELD_SIZE_M` at the 3D cursor when it is None.  ``settings``
    are ``skyaddon_field`` properties.  The spec is validated before anything changes."""
    scene, _ = properties.scene_settings(context_or_scene)
    created = region_object is None
    if created:
        region_object = bpy.data.objects.new("Cloud Field", None)
        # A unit cube scaled to the region (Blender caps an empty's display size at 1000).
        region_object.empty_display_type = "CUBE"
        region_object.empty_display_size = 0.5
        region_object.location = (scene.cursor.location.x, scene.cursor.location.y, 0.0)
        region_object.scale = (ranges.DEFAULT_FIELD_SIZE_M, ranges.DEFAULT_FIELD_SIZE_M, 100.0)
        _clouds_collection(scene).objects.link(region_object)
    elif region_object.type not in ("EMPTY", "MESH"):
        raise ValueError(f"region: {region_object.name!r} must be an empty or a plane, not {region_object.type}")
    field = region_object.skyaddon_field
    try:
        _check_settings(field, settings)
    except ValueError:
        if created:
            bpy.data.objects.remove(region_object)
        raise
    previous = {key: getattr(field, key) for key in (*settings, "is_field")}
    try:
        for key, value in settings.items():
            setattr(field, key, value)
        field.is_field = True
        _update_matrices(context_or_scene, scene)
        field_spec(region_object)
    except (ValueError, TypeError, AttributeError):
        if created:
            bpy.data.objects.remove(region_object)
        else:
            for key, value in previous.items():
                setattr(field, key, value)
        raise
    region_object.hide_render = True
    return region_object


def _check_settings(field, settings):
    """Refuse a setting Blender would clamp silently (coverage 1.5 would become 1): each
    number must lie in its property's range; the kernel's FieldSpec checks the rest."""
    for key, value in settings.items():
        prop = field.bl_rna.properties.get(key)
        if prop is None or key in ("is_field", "baked_hash", "baked_index", "editable_clouds"):
            raise ValueError(f"{key}: not a cloud field setting")
        if prop.type in ("FLOAT", "INT"):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"{key}: expected a number, got {value!r}")
            if not prop.hard_min <= value <= prop.hard_max:
                raise ValueError(f"{key}: must lie in [{prop.hard_min:g}, {prop.hard_max:g}], got {value:g}")


def scene_camera(scene):
    """The scene camera as a kernel PinholeCamera (render size and clip end), or None when it
    is not a perspective camera."""
    fov = convert.horizontal_fov_rad(scene)
    if fov is None:
        return None
    matrix = scene.camera.matrix_world
    eye = matrix.translation
    forward = (matrix.to_3x3() @ mathutils.Vector((0.0, 0.0, -1.0))).normalized()
    render = scene.render
    width = convert.render_width_px(scene)
    height = max(1, int(render.resolution_y * render.resolution_percentage // 100))
    return PinholeCamera.look_at(tuple(eye), tuple(eye + forward * 1000.0), fov, (width, height),
                                 far_m=float(scene.camera.data.clip_end))


def _field_collection(scene, field_obj):
    parent = _clouds_collection(scene)
    for child in parent.children:
        if child.get(properties.ROLE_KEY) == FIELD_COLLECTION_ROLE and child.get("skyaddon_field") == field_obj.name:
            return child
    collection = bpy.data.collections.new(f"{field_obj.name} Clouds")
    collection[properties.ROLE_KEY] = FIELD_COLLECTION_ROLE
    collection["skyaddon_field"] = field_obj.name
    parent.children.link(collection)
    return collection


def _apply_material(target, medium, settings, scene, built):
    """The field cloud's shared material (:func:`.materials.shared_field_material`: per medium
    and aerial slice), (re)built once per bake, hazed from its sector's slice, or from the
    whole camera table until the next set-up gives it one (:func:`..aerial.state.cloud_haze`)."""
    target["skyaddon_medium"] = json.dumps(medium.to_dict())
    material = shared_field_material(target)
    if material.name not in built:
        sun_rgb, sky_y = _sky_lighting(scene)
        _build_material(material, medium, settings.cloud_phase, settings.emissive_preview, sun_rgb, sky_y,
                        cloud_haze(scene, target))
        built.add(material.name)


def _field_hash(spec, editable, plan):
    payload = {"spec": spec.to_dict(), "editable": sorted(editable),
               "voxels": [[p.cloud.name, p.status, p.voxel_size_m] for p in plan.clouds]}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode("utf-8")).hexdigest()[:16]


def _field_pixels_per_voxel(scene):
    """Pixels per automatic voxel edge for the scene's quality level (``[clouds]
    field_pixels_per_voxel`` of its preset: coarser at preview, docs/BENCHMARKS.md)."""
    return quality.load_quality(scene.skyaddon.quality).field_pixels_per_voxel


def _field_step_rate(scene):
    """A field volume's ray-marching step in voxels for the scene's quality level (``[clouds]
    field_step_rate`` of its preset: 2 at preview, docs/BENCHMARKS.md "Cloud fields")."""
    return quality.load_quality(scene.skyaddon.quality).field_step_rate


_PLANS = {}
"""Field bake plans by the JSON of their inputs (the panel's status asks at every redraw)."""


def _plan(obj, scene, field):
    """The field's bake plan (``field_bake.plan_field_bake``) for the scene's camera, cached
    by its inputs: the field's spec and the clouds left in it, the camera, the voxel setting
    and the memory budget."""
    settings = obj.skyaddon_field
    camera = scene_camera(scene)
    voxel = None if (settings.voxel_size_auto and camera is not None) else settings.voxel_size_m
    ppv = _field_pixels_per_voxel(scene) if voxel is None else 1.0
    budget = common.memory_limit_bytes()
    view = None if camera is None else [*map(float, (*camera.location_m, *camera.forward, *camera.up)),
                                        float(camera.horizontal_fov_rad), *map(int, camera.resolution), camera.far_m]
    key = json.dumps({"spec": field.spec.to_dict(), "clouds": [c.name for c in field.clouds], "camera": view,
                      "voxel": voxel, "ppv": ppv, "budget": budget}, sort_keys=True, default=float)
    if key not in _PLANS:
        while len(_PLANS) >= 4:          # a few cameras or fields; never unbounded
            _PLANS.pop(next(iter(_PLANS)))
        _PLANS[key] = field_bake.plan_field_bake(field, voxel_size_m=voxel, camera=camera, pixels_per_voxel=ppv,
                                                 memory_budget_bytes=budget)
    return _PLANS[key]


def bake_and_apply_fields(context_or_scene, progress=None):
    """Bake every cloud field of the scene (module docstring); returns one dict per baked
    cloud, like :func:`.bake.bake_and_apply_clouds`, plus a ``field`` key."""
    scene, settings = properties.scene_settings(context_or_scene)
    _update_matrices(context_or_scene, scene)
    fields = cloud_fields(scene)
    results = []
    built = set()
    for number, obj in enumerate(fields):
        started = time.perf_counter()

        def field_progress(fraction, message, _n=number, _name=obj.name):
            if progress is not None:
                progress((_n + max(0.0, min(1.0, fraction))) / len(fields), f"{_name}: {message}")

        field = generated_field(obj, field_progress)
        plan = _plan(obj, scene, field)
        digest = hashlib.sha256(json.dumps(field.spec.to_dict(), sort_keys=True).encode()).hexdigest()[:16]
        out_dir = os.path.join(paths.cache_dir("fields"), digest)
        index = field_bake.bake_field(field, out_dir, plan, mode=BAKE_MODE, cache_dir=paths.cache_dir("clouds"),
                                      progress=field_progress, merge_azimuth_deg=ranges.FIELD_SECTOR_DEG)
        collection = _field_collection(scene, obj)
        existing = {o.get("skyaddon_volume_key"): o for o in list(collection.objects)
                    if o.get(properties.ROLE_KEY) == FIELD_VOLUME_ROLE}
        kept = set()
        entries = {e["name"]: e for e in index["clouds"]}
        step_rate = _field_step_rate(scene)
        volume_of = {}
        for volume_entry in index["volumes"]:
            # A merged grid is named by its content; a cloud's own grid by the cloud.
            key = volume_entry["clouds"][0] if BAKE_MODE == "per-cloud" else os.path.splitext(volume_entry["file"])[0]
            kept.add(key)
            target = existing.get(key)
            if target is None:
                data = bpy.data.volumes.new(f"{obj.name} {key}")
                target = bpy.data.objects.new(f"{obj.name} {key}", data)
                target[properties.ROLE_KEY] = FIELD_VOLUME_ROLE
                target["skyaddon_volume_key"] = key
                target["skyaddon_field"] = obj.name
                collection.objects.link(target)
            target["skyaddon_clouds"] = ",".join(volume_entry["clouds"])
            if volume_entry.get("azimuth_deg") is not None:
                target["skyaddon_azimuth_deg"] = volume_entry["azimuth_deg"]
            elif "skyaddon_azimuth_deg" in target:
                del target["skyaddon_azimuth_deg"]
            volume_of.update((name, target.name) for name in volume_entry["clouds"])
            data = target.data
            if bpy.path.abspath(data.filepath) != volume_entry["path"]:
                data.filepath = volume_entry["path"]
            check_grids_load(data, volume_entry["path"])
            data.render.space = "WORLD"
            data.render.precision = "FULL"
            # Cycles steps by the step size (0: the voxel) times the scene's step rate.
            voxel = float(volume_entry.get("voxel_size_m") or 0.0)
            data.render.step_size = step_rate * voxel if step_rate != 1.0 and voxel > 0.0 else 0.0
            target.matrix_world = mathutils.Matrix.Identity(4)
            _apply_material(target, CloudMedium(**volume_entry["medium"]), settings, scene, built)
        for key, stale in existing.items():
            if key not in kept:
                _remove_volume(stale)
        obj.skyaddon_field.baked_hash = _field_hash(field.spec, _editable(obj), plan)
        obj.skyaddon_field.baked_index = os.path.join(out_dir, "index.json")
        report = index["report"]
        for entry in entries.values():
            results.append({
                "cloud": entry["name"], "field": obj.name, "volume_object": volume_of.get(entry["name"]),
                "path": entry["path"], "content_hash": entry["content_hash"], "reused_cache": entry["reused"],
                "cache_note": entry.get("cache_note", ""), "files": artefacts.with_checksum(entry["path"]),
                "voxel_count": 0, "active_voxel_count": entry["active_voxels"],
                "bounds_min_m": entry["bounds_min_m"], "bounds_max_m": entry["bounds_max_m"],
                "voxel_size_m": entry["voxel_size_m"], "voxel_size_auto": bool(obj.skyaddon_field.voxel_size_auto),
                "file_bytes": entry["file_bytes"],
                "bake_seconds": entry["seconds"], "seconds": entry["seconds"]})
        results_field = {"field": obj.name, "clouds_in_field": report["clouds_in_field"],
                         "skipped_outside_view": report["skipped_outside_view"],
                         "skipped_beyond_far": report["skipped_beyond_far"], "baked": report["baked"],
                         "reused": report["reused"], "empty": report["empty"],
                         "volumes": len(index["volumes"]), "memory_message": report["memory_message"],
                         "seconds": time.perf_counter() - started}
        obj["skyaddon_field_report"] = json.dumps(results_field)
    _remove_orphan_field_volumes(scene, fields)
    if progress is not None and fields:
        progress(1.0, "fields baked")
    return results


def field_reports(scene):
    """The last bake's summary of every field (counts skipped outside the view or far)."""
    return [json.loads(obj["skyaddon_field_report"]) for obj in cloud_fields(scene) if "skyaddon_field_report" in obj]


def _remove_volume(obj):
    data = obj.data
    bpy.data.objects.remove(obj)
    if data is not None and data.users == 0:
        bpy.data.volumes.remove(data)


def _remove_orphan_field_volumes(scene, fields):
    """Field volumes whose field object is gone (deleted, or no longer a field)."""
    names = {f.name for f in fields}
    for obj in list(scene.objects):
        if obj.get(properties.ROLE_KEY) == FIELD_VOLUME_ROLE and obj.get("skyaddon_field") not in names:
            _remove_volume(obj)


def field_status(obj, scene):
    """'NOT_BAKED', 'MISSING_FILE', 'OUT_OF_DATE' or 'BAKED' for a field (panel)."""
    settings = obj.skyaddon_field
    if not settings.baked_hash:
        return "NOT_BAKED"
    if not os.path.isfile(settings.baked_index):
        return "MISSING_FILE"
    try:
        field = generated_field(obj)
        current = _field_hash(field.spec, _editable(obj), _plan(obj, scene, field))
    except (ValueError, MemoryError):
        return "OUT_OF_DATE"
    return "BAKED" if current == settings.baked_hash else "OUT_OF_DATE"


def make_editable(context_or_scene, field_obj, cloud_name="", near_m=None):
    """Turn one cloud of ``field_obj`` into a metaball proxy (Add Cloud's kind) and leave it
    out of the field: ``cloud_name``, or the cloud whose base centre is nearest ``near_m``
    (x, y) when it is empty.  Returns the proxy."""
    scene, settings = properties.scene_settings(context_or_scene)
    field = generated_field(field_obj)
    if not field.clouds:
        raise ValueError(f"field: {field_obj.name!r} has no clouds left")
    if cloud_name:
        chosen = [c for c in field.clouds if c.name == cloud_name]
        if not chosen:
            raise ValueError(f"cloud: {field_obj.name!r} has no cloud {cloud_name!r}")
        cloud = chosen[0]
    else:
        x, y = near_m if near_m is not None else (0.0, 0.0)
        cloud = min(field.clouds, key=lambda c: math.hypot(c.base_center_m[0] - x, c.base_center_m[1] - y))
    kind = cloud_types.TYPES[cloud.type]
    proxy = add_cloud_from_description(context_or_scene, cloud.description, preset=kind.preset,
                                       location_m=cloud.base_center_m, size_m=cloud.width_m, seed=cloud.seed,
                                       name=f"{field_obj.name} {cloud.name}")
    preset_sigma = cloud_kernel.load_cloud_preset(kind.preset).medium.sigma_t_max_per_m
    if preset_sigma > 0.0:
        proxy.skyaddon_cloud.density_scale = cloud.description.medium.sigma_t_max_per_m / preset_sigma
    editable = _editable(field_obj) | {cloud.name}
    field_obj.skyaddon_field.editable_clouds = ",".join(sorted(editable))
    # A grid of this cloud alone goes now; a merged grid keeps rendering it until the next
    # Bake Clouds merges its group again (the field's status says Out of date).
    collection = _field_collection(scene, field_obj)
    for obj in list(collection.objects):
        if obj.get("skyaddon_clouds") == cloud.name:
            _remove_volume(obj)
    return proxy
