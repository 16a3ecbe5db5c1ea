"""Bake Clouds: every proxy → ``kernels.clouds.bake_cloud`` (cached by content hash in
``cache_dir("clouds")``) → the Volume object "<name> Volume" with a cloud material.

The Volume sits at unit scale, with its render space World: the grid's voxels are already in
metres, and Cycles would scale an Object-space volume's density with the object (Blender
manual, Volume properties → Render → Space).  Its transform is the identity, or a shift of a
few decimetres that keeps its boundary faces out of its neighbours' planes
(``kernels.clouds.separation``), for every cloud Volume of the scene, fields' included.  The
metaball stays as the editable proxy, hidden in renders.  A proxy's voxel size is its
explicit one or, with Auto Voxel Size, the size at which a voxel covers about one pixel
(:func:`effective_voxel_size_m`).
"""
import hashlib
import json
import os
import time

import bpy
import mathutils

from ...kernels import clouds as cloud_kernel
from ...kernels import artefacts, common
from ...kernels.clouds import separation
from .. import paths, properties, scene_fit
from ..aerial.state import cloud_haze
from .fields import bake_and_apply_fields, cloud_fields
from .grids import check_grids_load
from .materials import MATERIAL_ROLE, VOLUME_ROLE, _build_material, _sky_lighting
from .steps import apply_volume_max_steps
from .proxies import _clouds_collection, _update_matrices, cloud_description, cloud_proxies


def effective_voxel_size_m(proxy, scene, description=None):
    """The voxel edge (m) a bake of ``proxy`` uses: its explicit ``voxel_size_m``, or with
    ``voxel_size_auto`` the size at which one voxel projects to about one pixel at the
    cloud's nearest point (:func:`.scene_fit.auto_cloud_voxel_size_m`; the explicit size
    when the scene has no perspective camera).  Rounded to 1 µm so that the cache key
    does not follow float noise of the camera matrix."""
    cloud = proxy.skyaddon_cloud
    if not cloud.voxel_size_auto or scene is None:
        return float(cloud.voxel_size_m)
    if description is None:
        description = cloud_description(proxy)
    auto = scene_fit.auto_cloud_voxel_size_m(scene, description.elements)
    return float(cloud.voxel_size_m) if auto is None else round(float(auto), 6)


def description_hash(description, cloud, voxel_size_m=None):
    """16 hex digits of sha256 over everything a bake of this proxy depends on, plus the
    material choice; the panel compares it with the hash stored at bake time."""
    payload = {"description": description.to_dict(),
               "voxel_size_m": cloud.voxel_size_m if voxel_size_m is None else voxel_size_m,
               "seed": cloud.seed}
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def _volume_object(proxy, scene):
    cloud = proxy.skyaddon_cloud
    obj = cloud.volume_object
    if obj is not None and obj.get(properties.ROLE_KEY) == VOLUME_ROLE and obj.type == "VOLUME":
        return obj
    name = f"{proxy.name} Volume"
    volume = bpy.data.volumes.new(name)
    obj = bpy.data.objects.new(name, volume)
    obj[properties.ROLE_KEY] = VOLUME_ROLE
    cloud.volume_object = obj
    return obj


def bake_and_apply_clouds(context_or_scene, progress=None):
    """Bake every cloud proxy of the scene and create/update its Volume object, then every
    cloud field (:func:`.fields.bake_and_apply_fields`).

    ``progress(fraction, message)`` covers all clouds together.  Returns one dict per
    cloud: names, VDB path, content hash, whether the cache was reused, voxel counts,
    world bounds (m) and seconds.
    """
    scene, settings = properties.scene_settings(context_or_scene)
    _update_matrices(context_or_scene, scene)
    proxies = cloud_proxies(scene)
    # First, so that a failing bake below cannot leave a deleted cloud rendering.
    _remove_orphan_volumes(scene, proxies)
    folder = paths.cache_dir("clouds")
    memory_limit = common.memory_limit_bytes()
    results = []
    for index, proxy in enumerate(proxies):
        t0 = time.perf_counter()
        description = cloud_description(proxy)
        cloud = proxy.skyaddon_cloud

        def cloud_progress(fraction, message, _i=index, _name=proxy.name):
            if progress is not None:
                progress((_i + max(0.0, min(1.0, fraction))) / len(proxies),
                         f"{_name}: {message}")

        voxel_size_m = effective_voxel_size_m(proxy, scene, description)
        result = cloud_kernel.bake_cloud(description, voxel_size_m=voxel_size_m,
                                   seed=cloud.seed, cache_dir=folder,
                                   memory_limit_bytes=memory_limit, progress=cloud_progress)
        obj = _volume_object(proxy, scene)
        volume = obj.data
        if bpy.path.abspath(volume.filepath) != result.path:
            volume.filepath = result.path
        check_grids_load(volume, result.path)
        volume.render.space = "WORLD"
        volume.render.precision = "FULL"
        obj.matrix_world = mathutils.Matrix.Identity(4)
        collection = _clouds_collection(scene)
        if obj.name not in collection.objects:
            collection.objects.link(obj)
        obj["skyaddon_medium"] = json.dumps(description.medium.to_dict())
        obj["skyaddon_proxy"] = proxy.name
        material = obj.active_material
        if material is None or material.get(properties.ROLE_KEY) != MATERIAL_ROLE:
            material = bpy.data.materials.new(f"{proxy.name} Cloud")
            material[properties.ROLE_KEY] = MATERIAL_ROLE
            volume.materials.clear()
            volume.materials.append(material)
        sun_rgb, sky_y = _sky_lighting(scene)
        _build_material(material, description.medium, settings.cloud_phase,
                        settings.emissive_preview, sun_rgb, sky_y, cloud_haze(scene, obj))
        proxy.hide_render = True
        cloud.baked_hash = description_hash(description, cloud, voxel_size_m)
        cloud.baked_path = result.path
        results.append({
            "cloud": proxy.name,
            "volume_object": obj.name,
            "path": result.path,
            "content_hash": result.content_hash,
            "reused_cache": bool(result.reused_cache),
            "cache_note": result.cache_note,
            "files": artefacts.with_checksum(result.path),
            "voxel_count": int(result.voxel_count),
            "active_voxel_count": int(result.active_voxel_count),
            "bounds_min_m": [float(v) for v in result.bounds_min_m],
            "bounds_max_m": [float(v) for v in result.bounds_max_m],
            "voxel_size_m": float(voxel_size_m),
            "voxel_size_auto": bool(cloud.voxel_size_auto),
            "file_bytes": int(result.file_bytes),
            "bake_seconds": float(result.seconds),
            "seconds": time.perf_counter() - t0,
        })
    fields = cloud_fields(scene)
    if fields:
        share = len(proxies) / (len(proxies) + len(fields))

        def field_progress(fraction, message):
            if progress is not None:
                progress(share + (1.0 - share) * fraction, message)
        results.extend(bake_and_apply_fields(context_or_scene, progress=field_progress))
    _separate_volumes(scene, results)
    apply_volume_max_steps(scene, only_if_ours=True)      # the new grids' sizes and steps
    if progress is not None and (proxies or fields):
        progress(1.0, "clouds baked")
    return results


def _separate_volumes(scene, results):
    """Shift the scene's cloud Volumes (hero and field ones, in name order) apart so that no
    two neighbours share a boundary plane (``kernels.clouds.separation``); ``results`` are the
    bakes' reports, which give each Volume's box and voxel size."""
    boxes = {}
    for result in results:
        name, low, high = result.get("volume_object"), result.get("bounds_min_m"), result.get("bounds_max_m")
        if name is None or low is None or high is None:
            continue            # an empty cloud: no voxels, no boundary
        box = boxes.setdefault(name, [list(low), list(high), float(result["voxel_size_m"])])
        box[0] = [min(a, b) for a, b in zip(box[0], low)]
        box[1] = [max(a, b) for a, b in zip(box[1], high)]
    names = sorted(n for n in boxes if n in scene.objects)
    if not names:
        return
    shifts = separation.boundary_shifts([boxes[n][0] for n in names], [boxes[n][1] for n in names],
                                        [boxes[n][2] for n in names])
    for name, shift in zip(names, shifts):
        matrix = mathutils.Matrix.Translation((shift, shift, shift))
        obj = scene.objects[name]
        if obj.matrix_world != matrix:
            obj.matrix_world = matrix


def remove_orphan_volumes(scene):
    """Delete the add-on's cloud volumes whose proxy was deleted; returns their names."""
    return _remove_orphan_volumes(scene, cloud_proxies(scene))


def _remove_orphan_volumes(scene, proxies):
    """Delete the add-on's cloud volumes whose proxy was deleted (they would keep
    rendering a cloud the artist removed).  Only role-tagged volumes are considered."""
    live = {p.skyaddon_cloud.volume_object for p in proxies}
    removed = []
    for obj in list(scene.objects):
        if obj.type == "VOLUME" and obj.get(properties.ROLE_KEY) == VOLUME_ROLE and obj not in live:
            removed.append(obj.name)
            volume = obj.data
            materials = [m for m in volume.materials if m is not None and
                         m.get(properties.ROLE_KEY) == MATERIAL_ROLE]
            bpy.data.objects.remove(obj)
            if volume.users == 0:
                bpy.data.volumes.remove(volume)
            for material in materials:
                if material.users == 0:
                    bpy.data.materials.remove(material)
    return removed


def cloud_status(proxy, scene=None):
    """'NOT_BAKED', 'MISSING_FILE', 'OUT_OF_DATE' or 'BAKED' for a proxy (panel); an
    automatic voxel size is worked out with ``scene``'s camera when given."""
    cloud = proxy.skyaddon_cloud
    if not cloud.baked_hash or cloud.volume_object is None:
        return "NOT_BAKED"
    if not os.path.isfile(cloud.baked_path):
        return "MISSING_FILE"
    try:
        description = cloud_description(proxy)
        current = description_hash(description, cloud, effective_voxel_size_m(proxy, scene, description))
    except (ValueError, TypeError, ImportError):
        return "OUT_OF_DATE"
    return "BAKED" if current == cloud.baked_hash else "OUT_OF_DATE"
