"""The one headless code path: build scene → bake sky → bake clouds → set up → render → write.

``blender -c skyaddon render``, ``python -m skyaddon render`` and
``blender -b file.blend -P skyaddon/batch_render.py`` all parse their arguments with
:mod:`.cli` into a :class:`RenderRequest` and call :func:`run`.  Every stage prints one
progress line on stderr (``skyaddon: [3/7] bake sky: 4.2 s``) and is timed; the report
(parameters, per-stage timings, the sky and cloud bakes, the camera, the outputs) is
written next to the images as ``<name>.json``.

Bad input is refused before any expensive work (:mod:`.request`); outputs are written
atomically (:mod:`.outputs`).

The report's ``scene_needs`` says what was modelled because the scene needs it: the sky
texture size (auto from the camera and resolution), the sky tolerance and the measured
settings it chose, the species left out, each cloud's voxel size (auto or explicit),
the Volume objects and volume bounces (none without clouds), and which bakes were reused.

A sun sweep (``--frames 20,10,5``) or a time-lapse (``--time START/END/STEP --location …``)
is a list of frames, each with its sun (and time) in the request (``RenderRequest.sun_frames``);
one image per frame, ``<name>_f000.png`` ….  The sky is baked only where the sun has moved
enough to change it beyond the sky tolerance (:mod:`..sky.time_lapse`); the clouds are baked
once (their density does not depend on the sun).  The report's ``frames`` say per frame the
sun, the time, which sky bakes were used, whether the frame was re-baked or interpolated, and
``time_lapse`` counts the bakes.
"""
import dataclasses
import datetime
import math
import os
import re
import sys
import time

import bpy

from ...kernels import common
from .. import properties, render_setup
from ..clouds import FIELD_VOLUME_ROLE, bake_and_apply_clouds, field_reports
from ..scenes import build_scene
from ..aerial.scene import apply_aerial_perspective
from ..sky import bake_and_apply_sky
from ..sky.time_lapse import TimeLapseSky, set_frame_sun
from .outputs import _addon_version, hide_for_this_run, write_outputs
from .errors import PipelineError, one_line
from .request import validate


STAGES = ("validate", "build scene", "bake sky", "bake clouds", "setup render", "render", "write outputs")


class _Stages:
    """Times the stages and prints one line per finished stage.

    ``timings`` holds each stage's total over all frames; ``frame_timings`` the
    seconds of the current frame (reset by :meth:`new_frame`), for the per-frame report.
    """

    def __init__(self, log):
        self.log = log
        self.timings = {}
        self.frame_timings = {}

    def new_frame(self):
        self.frame_timings = {}

    def run(self, name, function, *args, detail=None, **kwargs):
        index = STAGES.index(name) + 1
        start = time.perf_counter()
        try:
            result = function(*args, **kwargs)
        except PipelineError:
            raise
        except (ValueError, MemoryError, OSError, RuntimeError, KeyError) as exc:
            # Kernel and add-on errors already name their field; prefix the stage.
            raise PipelineError(f"{name}: {one_line(exc)}") from exc
        seconds = time.perf_counter() - start
        self.timings[name] = self.timings.get(name, 0.0) + seconds
        self.frame_timings[name] = self.frame_timings.get(name, 0.0) + seconds
        suffix = f" ({detail})" if detail else ""
        self.log(f"skyaddon: [{index}/{len(STAGES)}] {name}{suffix}: {seconds:.2f} s")
        return result


def _stderr(line):
    print(line, file=sys.stderr, flush=True)


def run(request, *, log=_stderr):
    """Render ``request``; returns the report dict (also written as JSON).

    Raises :class:`PipelineError` with a one-line reason on any failure.
    """
    started = time.perf_counter()
    stages = _Stages(log)
    plan = stages.run("validate", validate, request)
    scene, built = stages.run("build scene", build, request, plan)
    suns = list(request.sun_frames) or [None]
    time_lapse = None
    if len(suns) > 1:
        # A sweep or a time-lapse: the key skies are baked on the first frame, the others reuse them.
        time_lapse = TimeLapseSky.for_frames(scene, suns, progress=_progress_printer(log, "sky"))
    cloud_results = []
    frames = []
    render_settings = None
    for frame_index, sun in enumerate(suns):
        stages.new_frame()
        tag = f"frame {frame_index + 1}/{len(suns)}" if len(suns) > 1 else None
        if sun is not None:
            set_frame_sun(scene, sun["sun_elevation_deg"], sun.get("sun_azimuth_deg"))
        if time_lapse is not None:
            sky = stages.run("bake sky", lambda i=frame_index: common.jsonable(time_lapse.apply(i)), detail=tag)
        else:
            sky = stages.run("bake sky", bake_sky, scene, log, detail=tag)
        aerial = None
        if frame_index > 0:
            # A new sun, a new table: the air in front of the scene follows the sky.
            aerial = stages.run("bake sky", apply_aerial, scene, log, detail=f"{tag}, aerial perspective")
        if frame_index == 0:
            cloud_results = stages.run("bake clouds", bake_clouds, scene, request, log)
            # An open .blend may hold volumes of its own: let render_setup look for them.
            has_clouds = None if request.use_open_file else bool(cloud_results)
            render_settings = stages.run("setup render", setup_render, scene, request, plan, has_clouds)
            aerial = render_settings["aerial_perspective"]
        elif cloud_results and request.emissive_preview:
            # The emissive preview's glow follows the sun colour: refresh the materials
            # (the density grids come from the cache).
            stages.run("bake clouds", bake_clouds, scene, request, log, detail=tag)
        stages.run("render", render, scene, log, detail=tag)
        name = plan["basename"] if len(suns) == 1 else f"{plan['basename']}_f{frame_index:03d}"
        save_blend_to = plan["save_blend"] if frame_index == 0 else ""
        outputs = stages.run("write outputs", write_outputs, scene, plan["out_dir"], name, save_blend_to,
                             detail=tag)
        frames.append({
            "index": frame_index,
            "time": (sun or {}).get("time"),
            "sun_elevation_deg": float(scene.skyaddon.sun_elevation_deg),
            "sun_azimuth_deg": float(scene.skyaddon.sun_azimuth_deg),
            "exposure_ev": float(scene.view_settings.exposure),
            "outputs": outputs,
            "sky": sky,
            "aerial_perspective": aerial,
            "timings_s": dict(stages.frame_timings),
        })

    report = {
        "skyaddon": _addon_version(),
        "blender": bpy.app.version_string,
        "created_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "command": list(request.argv),
        "request": dataclasses.asdict(request),
        "scene": {"name": scene.name, "source": plan["source"], **built},
        "render": render_settings,
        "camera": camera_parameters(scene),
        "clouds": cloud_results,
        "scene_needs": scene_needs_report(scene, next((f["sky"] for f in frames if "inputs" in f["sky"]), None),
                                          cloud_results, frames[0]["aerial_perspective"]),
        "time_lapse": None if time_lapse is None else dict(time_lapse.summary(), place=request.place),
        "frames": frames,
        "timings_s": stages.timings,
    }
    json_path = os.path.join(plan["out_dir"], plan["basename"] + ".json")
    report["outputs"] = [path for frame in frames for path in frame["outputs"].values()] + [json_path]
    report["timings_s"] = dict(stages.timings)
    report["timings_s"]["total"] = time.perf_counter() - started
    if time_lapse is not None:
        time_lapse.close()
    common.write_json_atomic(json_path, report)
    log(f"skyaddon: done in {report['timings_s']['total']:.1f} s: {json_path}")
    return report


def build(request, plan):
    """The scene to render: a built-in scene in an empty file, or the open .blend's scene,
    with the request's overrides; the render size is set here, before the sky bake (an
    auto sky texture follows it), by the one writer of it (``render_setup.apply_resolution``)."""
    if request.use_open_file:
        if request.blend_path:
            bpy.ops.wm.open_mainfile(filepath=os.path.abspath(request.blend_path), load_ui=False)
        scene = bpy.context.scene
        if not hasattr(scene, "skyaddon"):
            raise PipelineError("build scene: the skyaddon add-on is not enabled (scene.skyaddon is missing)")
        built = {"buildings": None, "clouds": [o.name for o in scene.objects
                                               if getattr(o, "skyaddon_cloud", None) and o.skyaddon_cloud.is_cloud]}
        if not request.clouds:
            _disable_clouds(scene)
            built["clouds"] = []
    else:
        spec = plan["spec"]
        bpy.ops.wm.read_homefile(use_empty=True)
        scene = bpy.context.scene
        scene.name = spec.name
        built = build_scene(spec, scene, with_clouds=request.clouds)
    if scene.camera is None:
        raise PipelineError(f"build scene: scene {scene.name!r} has no camera")

    settings = scene.skyaddon
    if request.sun_elevation_deg is not None or request.sun_azimuth_deg is not None:
        settings.sun_source = "MANUAL"
    if request.sun_elevation_deg is not None:
        settings.sun_elevation_deg = request.sun_elevation_deg
    if request.sun_azimuth_deg is not None:
        settings.sun_azimuth_deg = request.sun_azimuth_deg % 360.0
    # An open .blend keeps its own render size (the one its camera was framed for).
    render_setup.apply_resolution(scene, plan["preset"], keep_file_size=request.use_open_file,
                                  width=request.width, height=request.height)
    if request.sky_tolerance is not None:
        settings.sky_tolerance = request.sky_tolerance
    if request.sky_texture_width:
        settings.texture_size = "EXPLICIT"
        settings.texture_width = request.sky_texture_width
    # A cloud's or a field's voxel size and seed (a field's seed: another population, each
    # cloud's noise included; its voxel size: every cloud of the field at that size).
    for obj in scene.objects:
        for target, marker in ((getattr(obj, "skyaddon_cloud", None), "is_cloud"),
                               (getattr(obj, "skyaddon_field", None), "is_field")):
            if target is None or not getattr(target, marker):
                continue
            if request.voxel_size_m is not None:
                target.voxel_size_m = request.voxel_size_m
                target.voxel_size_auto = False      # an explicit size wins
            if request.seed is not None:
                target.seed = request.seed
    settings.emissive_preview = bool(request.emissive_preview)
    if request.aerial_perspective:
        settings.aerial_perspective = request.aerial_perspective
    return scene, built


def scene_needs_report(scene, sky, clouds, aerial=None):
    """What was modelled because the scene needs it (the JSON report's "scene_needs");
    ``sky`` is the first frame's bake that has inputs (None when every frame is night),
    ``aerial`` the first frame's aerial-perspective decision (``aerial.scene``)."""
    settings = scene.skyaddon
    sky = sky or {"inputs": {"width": None, "height": None}}
    return {
        "sky_texture": {"mode": settings.texture_size,
                        "size": [sky["inputs"]["width"], sky["inputs"]["height"]]},
        "sky_tolerance": float(settings.sky_tolerance),
        "sky_settings": sky["inputs"].get("sky_settings"),
        "neglected_species": list(sky.get("neglected_species", [])),
        "clouds": [{"cloud": c["cloud"], "voxel_size_m": c["voxel_size_m"],
                    "voxel_size_auto": c.get("voxel_size_auto", False),
                    "reused_cache": c["reused_cache"]} for c in clouds],
        "cloud_fields": field_reports(scene),   # per field: clouds skipped outside the view / beyond far
        "volume_objects": sum(1 for o in scene.objects if o.type == "VOLUME" and not o.hide_render),
        "volume_bounces": int(scene.cycles.volume_bounces),
        "sky_reused_cache": bool(sky.get("reused_cache")),
        "aerial_perspective": aerial,
    }


def _disable_clouds(scene):
    """--no-clouds on an existing file: hide the baked cloud volumes for this run (a
    run-only change, undone in a --save-blend copy) and skip their bake; the clouds' own
    flags stay as they are."""
    for obj in scene.objects:
        cloud = getattr(obj, "skyaddon_cloud", None)
        if cloud is not None and cloud.is_cloud and cloud.volume_object is not None:
            hide_for_this_run(cloud.volume_object)
        elif obj.type == "VOLUME" and obj.get(properties.ROLE_KEY) == FIELD_VOLUME_ROLE:
            hide_for_this_run(obj)


def _progress_printer(log, label):
    """A kernel progress callback that prints at most one line per 10 % step."""
    state = {"step": -1}

    def progress(fraction, message):
        step = int(max(0.0, min(1.0, fraction)) * 10)
        if step > state["step"]:
            state["step"] = step
            log(f"skyaddon:       {label} {100 * step // 10:3d} % {message}")
    return progress


def bake_sky(scene, log):
    result = bake_and_apply_sky(scene, progress=_progress_printer(log, "sky"))
    if result.get("cache_note"):
        log(f"skyaddon:       sky: {result['cache_note']}")
    return common.jsonable(result)


def apply_aerial(scene, log):
    decision = common.jsonable(apply_aerial_perspective(scene))
    log(f"skyaddon:       aerial perspective: {scene.skyaddon.aerial_state}")
    return decision


def bake_clouds(scene, request, log):
    if not request.clouds:
        return []
    results = bake_and_apply_clouds(scene, progress=_progress_printer(log, "clouds"))
    for result in results:
        if result.get("cache_note"):
            log(f"skyaddon:       clouds: {result['cloud']}: {result['cache_note']}")
    return common.jsonable(results)


def setup_render(scene, request, plan, has_clouds):
    """The quality level's Cycles settings, with the request's samples and device, then aerial
    perspective (which needs the clouds baked and the sky's sun); the render size stays the
    one :func:`build` set (the sky was baked for it)."""
    settings = render_setup.apply_quality(scene, plan["preset"], emissive_preview=request.emissive_preview,
                                          has_clouds=has_clouds, resolution=False, samples=request.samples,
                                          all_threads=True)
    settings = dict(common.jsonable(settings))
    settings["aerial_perspective"] = common.jsonable(apply_aerial_perspective(scene))
    settings["device"] = render_setup.apply_device(scene, plan["gpu"])
    if request.camera == "panorama":
        settings["camera"] = _panorama_camera(scene).name
    return settings


def _panorama_camera(scene):
    """An equirectangular camera at the scene camera's position, level, looking north (+Y).

    Cycles' equirectangular camera maps the full sphere (checked with emissive markers):
    the image centre looks north, east (+X) is a quarter of the width to the right, the
    top row is the zenith.  So pixel column c of W has compass azimuth
    ((c + ½)/W − ½)·360° and row r of H (top = 0) elevation 90° − (r + ½)/H·180°.
    """
    data = bpy.data.cameras.new("Panorama Camera")
    data.type = "PANO"
    data.panorama_type = "EQUIRECTANGULAR"
    data.clip_start = scene.camera.data.clip_start
    data.clip_end = scene.camera.data.clip_end
    obj = bpy.data.objects.new("Panorama Camera", data)
    obj.location = scene.camera.matrix_world.translation
    obj.rotation_euler = (math.pi / 2, 0.0, 0.0)
    scene.collection.objects.link(obj)
    scene.camera = obj
    return obj


def camera_parameters(scene):
    """Enough of the camera to project world points to pixels (tests and compositing)."""
    camera = scene.camera
    data = camera.data
    frame = [list(v) for v in data.view_frame(scene=scene)]
    return {
        "name": camera.name,
        "type": data.type,
        "panorama_type": getattr(data, "panorama_type", None) if data.type == "PANO" else None,
        "matrix_world": [list(row) for row in camera.matrix_world],
        "lens_mm": data.lens,
        "sensor_width_mm": data.sensor_width,
        "sensor_fit": data.sensor_fit,
        "view_frame_camera_space": frame,
        "resolution": [scene.render.resolution_x, scene.render.resolution_y],
    }


def render(scene, log=_stderr):
    """Render with Cycles, logging the sample count at every 10 % (long final renders)."""
    progress = _progress_printer(log, "render")

    def on_stats(stats):
        # Cycles reports e.g. "... | Sample 16/64" (Blender API, bpy.app.handlers.render_stats).
        text = stats if isinstance(stats, str) else str(stats)
        match = re.search(r"Sample (\d+)/(\d+)", text)
        if match and int(match.group(2)) > 0:
            progress(int(match.group(1)) / int(match.group(2)), match.group(0))

    bpy.app.handlers.render_stats.append(on_stats)
    try:
        bpy.ops.render.render(write_still=False, scene=scene.name)
    finally:
        bpy.app.handlers.render_stats.remove(on_stats)
