"""Bake Sky: ``sky_inputs`` → ``kernels.sky.bake_equirect`` → EXR in the user cache → world,
sun and film exposure.

Baked files are named by a hash of every input, so a re-bake with nothing changed loads
the cached EXR (plus a JSON sidecar with the sun, which the EXR cannot hold) — but only
when the EXR matches the checksum written with it (:mod:`kernels.artefacts`): a file cut
short by a kill or a full disk is baked again, and the result's ``cache_note`` says so.
After Blender loads the image, :func:`.world._load_image` checks that it has pixels.  The film
exposure puts the sky's solid-angle mean luminance (the kernel's, ``SkyBake.mean_luminance_cd_m2``)
at middle grey (:func:`..convert.exposure_ev`).  When the scene used another world, that
world stays in the file (a fake user keeps it from being purged on save) and the result
says it was replaced as the scene's world.
"""
import json
import os
import time

import numpy as np

from ...kernels import artefacts, common
from ...kernels import sky as sky_kernel
from .. import convert, paths, properties
from .inputs import WORKING_SPACE, inputs_hash, kernel_call, sky_inputs
from .sun import _build_sun
from .world import _build_world, _load_image


def multiple_scattering_cache_dir():
    """The folder of the multiple-scattering tables (per atmosphere and wavelength set, by content
    hash; kernels.sky.ms_cache), shared by the sky bake and the aerial perspective."""
    return paths.cache_dir("sky-tables")


def _read_sidecar(json_path):
    try:
        with open(json_path, encoding="utf-8") as handle:
            data = json.load(handle)
        data["sun"] = sky_kernel.SunLamp.from_dict(data["sun"]).to_dict()
        float(data["mean_luminance_cd_m2"])
        return data
    except (OSError, ValueError, KeyError, TypeError):
        return None


def baked_sky_record(scene):
    """The sidecar record of the scene's last sky bake (sun, mean luminance, inputs), or None."""
    path = scene.skyaddon.sky_baked_path
    return _read_sidecar(os.path.splitext(path)[0] + ".json") if path else None


def bake_sky_file(scene, progress=None, inputs=None, find_only=False):
    """Bake (or reuse) the sky EXR for ``scene`` (or for ``inputs`` from :func:`.inputs.sky_inputs`);
    returns the sidecar record + timings.  ``find_only``: None instead of a bake when the cache
    holds no verified one."""
    t0 = time.perf_counter()
    inputs = sky_inputs(scene) if inputs is None else inputs
    digest = inputs_hash(inputs)
    folder = paths.cache_dir("sky")
    exr_path = os.path.join(folder, f"sky-{digest}.exr")
    json_path = os.path.join(folder, f"sky-{digest}.json")
    timings = {"inputs_s": time.perf_counter() - t0}

    record, cache_note = None, ""
    if os.path.isfile(exr_path):
        damaged = artefacts.verify(exr_path)
        if damaged is None:
            record = _read_sidecar(json_path)
            if record is None:
                cache_note = f"cached {os.path.basename(exr_path)} not reused: its sun sidecar is unreadable; baked again"
        else:
            cache_note = f"cached {os.path.basename(exr_path)} not reused: {damaged}; baked again"
    if record is None and find_only:
        return None
    if record is not None:
        record["reused_cache"] = True
        timings["bake_s"] = 0.0
        timings["write_s"] = 0.0
    else:
        t1 = time.perf_counter()
        call = kernel_call(inputs)
        neglected = call.neglected
        timings["neglect_s"] = time.perf_counter() - t1
        width, height = call.width, call.height
        t1 = time.perf_counter()
        try:
            # The multiple-scattering tables (per atmosphere and wavelength set) are cached
            # beside the baked skies, in the extension's user cache.
            bake = sky_kernel.bake_equirect(call.model, call.sun_dir, width, height, progress=progress,
                                            memory_limit_bytes=common.memory_limit_bytes(),
                                            cache_dir=multiple_scattering_cache_dir(), **call.kwargs)
        except MemoryError as exc:
            # The kernel states the bytes needed; say which setting to lower.
            raise type(exc)(f"texture_width: {exc}") from None
        timings["bake_s"] = time.perf_counter() - t1
        image = np.asarray(bake.image, dtype=np.float32)
        if image.shape != (height, width, 3) or not np.all(np.isfinite(image)):
            raise RuntimeError(f"kernels.sky.bake_equirect returned an invalid image "
                               f"(shape {image.shape}, finite={bool(np.all(np.isfinite(image)))})")
        t2 = time.perf_counter()
        sky_kernel.write_exr(exr_path, image)
        artefacts.record(exr_path)   # then the sidecar: a sidecar always means a verified image
        record = {
            "inputs": inputs,
            "hash": digest,
            "sun": bake.sun.to_dict(),
            "mean_luminance_cd_m2": float(bake.mean_luminance_cd_m2),
            "working_space": bake.working_space,
            "parameters": common.jsonable(dict(bake.parameters, neglected_species=neglected,
                                               sky_tolerance=inputs.get("sky_tolerance", 0.0))),
            "neglected_species": neglected,
        }
        common.write_json_atomic(json_path, record, sort_keys=True)
        timings["write_s"] = time.perf_counter() - t2
        record["reused_cache"] = False
    record["image_path"] = exr_path
    record["sidecar_path"] = json_path
    record["files"] = artefacts.with_checksum(exr_path) + [json_path]
    record["cache_note"] = cache_note
    record["hash"] = digest
    record["timings_s"] = timings
    return record


def bake_and_apply_sky(context_or_scene, progress=None):
    """Bake (or reuse) the sky and make "Sky World" + "Sky Sun" the scene's sky and sun.

    ``progress(fraction, message)`` is forwarded to the kernel.  Returns a JSON-ready dict:
    inputs, hash, image path, whether the cache was reused, the sun lamp values, the
    exposure set, the world it replaced (kept in the file) and per-stage timings.
    """
    scene, settings = properties.scene_settings(context_or_scene)
    t0 = time.perf_counter()
    record = bake_sky_file(scene, progress=progress)
    t1 = time.perf_counter()

    image = _load_image(record["image_path"], record.get("working_space", WORKING_SPACE))
    world = _build_world(image)
    replaced_world = None
    if scene.world is not None and scene.world != world:
        replaced_world = scene.world.name
        scene.world.use_fake_user = True
    scene.world = world
    sun_obj = _build_sun(scene, record["sun"])
    warnings = []
    if replaced_world:
        warnings.append(f"'{replaced_world}' was replaced as the scene's world; it is kept "
                        "in the file")
    other_suns = [o.name for o in scene.objects if o.type == "LIGHT" and o.data.type == "SUN"
                  and o != sun_obj and not o.hide_render]
    if other_suns:
        warnings.append("other sun lamps also light the scene: " + ", ".join(other_suns))

    exposure = convert.exposure_ev(record["mean_luminance_cd_m2"])
    scene.view_settings.exposure = exposure

    settings.sky_baked_hash = record["hash"]
    settings.sky_baked_path = record["image_path"]
    timings = dict(record["timings_s"])
    timings["apply_s"] = time.perf_counter() - t1
    timings["total_s"] = time.perf_counter() - t0
    return {
        "inputs": record["inputs"] if "inputs" in record else sky_inputs(scene),
        "hash": record["hash"],
        "image_path": record["image_path"],
        "reused_cache": record["reused_cache"],
        "cache_note": record["cache_note"],
        "files": record["files"],
        "world": world.name,
        "sun_object": sun_obj.name,
        "sun": record["sun"],
        "mean_luminance_cd_m2": record["mean_luminance_cd_m2"],
        "exposure_ev": exposure,
        "replaced_world": replaced_world,
        "warnings": warnings,
        "parameters": record.get("parameters", {}),
        "neglected_species": record.get("neglected_species", []),
        "sky_tolerance": record["inputs"].get("sky_tolerance", 0.0) if "inputs" in record else 0.0,
        "timings_s": timings,
    }


def sky_status(scene):
    """'NOT_BAKED', 'MISSING_FILE', 'OUT_OF_DATE' or 'BAKED' (for the panel)."""
    settings = scene.skyaddon
    if not settings.sky_baked_hash:
        return "NOT_BAKED"
    if not os.path.isfile(settings.sky_baked_path):
        return "MISSING_FILE"
    try:
        current = inputs_hash(sky_inputs(scene))
    except (ValueError, ImportError):
        return "OUT_OF_DATE"
    return "BAKED" if current == settings.sky_baked_hash else "OUT_OF_DATE"
