"""What one worker process does for a distributed render: a shared bake, or one frame.

Each entry takes plain data (the request as a dict, a frame as a dict) and returns plain data
and file bytes, so nothing here depends on a shared file system:

* :func:`bake_clouds` builds the scene and runs the pipeline's own cloud bake stage (its cache,
  its content-hash file names); :func:`bake_sky` bakes one sky for the inputs the driver computed
  (:func:`..sky.bake_sky_file`, the same cached file a serial run writes); both return the baked
  files packed (:func:`.bake_cache.pack`);
* :func:`render_frame` installs the bakes it was given into this machine's cache
  (:func:`.bake_cache.install`: under a lock, verified), then runs the pipeline's stages for
  one frame (validate, build scene, bake sky, bake clouds, setup render, render, write
  outputs), so the bakes are found and reused.  It writes the images into a private
  staging folder under the system's temporary folder and returns their bytes and SHA-256;
  the driver writes them into ``--out``.  A worker killed mid-frame therefore never leaves
  anything in ``--out``; its staging folder is removed by the next task on that machine.

With ``--blend`` every machine opens the file at the same path, and a task refuses a file whose
SHA-256 is not the driver's (:func:`check_blend`): a frame never renders another version of the scene.

The frame is the serial pipeline's frame: the same request with the frame's sun set before
the scene is built, so the same seed gives the same pixels.  A frame of a sequence gets its sky
from the driver's plan (``frame["sky_job"]``, :meth:`..sky.time_lapse.TimeLapseSky.replay`): the key
bakes it names, the interpolation weight, the exposure a night frame carries over; so it is the
serial sequence's frame, not a frame rendered alone.  ``threads`` fixes Cycles'
thread count (one worker per core group); None keeps the pipeline's automatic count.
"""
import contextlib
import dataclasses
import os
import shutil
import tempfile
import time

from ...kernels import artefacts, common
from .. import paths
from ..sky import bake_sky_file, inputs_hash
from ..sky.time_lapse import TimeLapseSky
from ..pipeline import PipelineError, RenderRequest, validate
from ..pipeline.outputs import write_outputs
from ..pipeline.run import (_Stages, bake_clouds as bake_clouds_stage, bake_sky as bake_sky_stage, build,
                            camera_parameters, render, scene_needs_report, setup_render)
from . import bake_cache, ms_tables

STAGING_PREFIX = "skyaddon-frame-"


def _quiet(_line):
    """Worker-side stage lines are not printed (the driver prints one line per frame)."""


def _request(request_fields, frame, out_dir):
    fields = {f.name for f in dataclasses.fields(RenderRequest)}
    values = {k: v for k, v in request_fields.items() if k in fields}
    values["argv"] = tuple(values.get("argv") or ())
    values.update(out_dir=out_dir, basename=frame["name"], sun_frames=(), place=None,
                  save_blend=os.path.join(out_dir, "scene.blend") if frame.get("save_blend") else "")
    if frame.get("sun_elevation_deg") is not None:
        values["sun_elevation_deg"] = frame["sun_elevation_deg"]
    if frame.get("sun_azimuth_deg") is not None:
        values["sun_azimuth_deg"] = frame["sun_azimuth_deg"]
    return RenderRequest(**values)


def remove_stale_staging(root=None):
    """Remove staging folders left by worker processes that no longer exist; returns them."""
    return artefacts.remove_stale_folders(root or tempfile.gettempdir(), STAGING_PREFIX)


class _Staging:
    """A private folder for one task's files, removed afterwards (also after an error)."""

    def __enter__(self):
        remove_stale_staging()
        self.path = tempfile.mkdtemp(prefix=f"{STAGING_PREFIX}{os.getpid()}-")
        return self.path

    def __exit__(self, *exc):
        shutil.rmtree(self.path, ignore_errors=True)
        return False


def check_blend(request_fields, frame):
    """A worker renders the driver's ``--blend`` file, not another version of it at the same path.

    ``frame["blend_sha256"]`` is the SHA-256 the driver read (and hashed into the request hash);
    a missing file is left to :func:`..pipeline.validate`, which names ``--blend``.
    """
    expected, path = frame.get("blend_sha256"), request_fields.get("blend_path")
    if not expected or not path or not os.path.isfile(path):
        return
    got = artefacts.file_sha256(path)
    if got != expected:
        raise PipelineError(f"--blend: {path} on this machine is not the driver's file (SHA-256 {got[:12]}, "
                            f"the driver's {expected[:12]}); give every machine the same file at the same path")


def _prepared_scene(request_fields, frame, staging):
    check_blend(request_fields, frame)
    stages = _Stages(_quiet)
    request = _request(request_fields, frame, staging)
    plan = stages.run("validate", validate, request)
    scene, built = stages.run("build scene", build, request, plan)
    return stages, request, plan, scene, built


def _shared(request_fields):
    """True when every worker reads one cache folder (``--cache``): no bytes to ship."""
    return bool(request_fields.get("cache_dir"))


def _locked(kind, key):
    """The lock of one bake key in this machine's (or the shared) cache folder of ``kind``."""
    return bake_cache.locked(paths.cache_dir(kind), key)


def bake_clouds(request_fields, frame):
    """Bake the request's clouds; ``{"kind", "files", "clouds", "timings_s", "multiple_scattering_computed"}``."""
    mark = ms_tables.computed_mark()
    with paths.cache_root(request_fields.get("cache_dir")), _Staging() as staging:
        stages, request, _plan, scene, _built = _prepared_scene(request_fields, frame, staging)
        with _locked("clouds", frame["clouds_key"]):
            clouds = stages.run("bake clouds", bake_clouds_stage, scene, request, _quiet)
        files = bake_cache.pack((path for c in clouds for path in c["files"]),   # VDB + its checksum
                                data=not _shared(request_fields))
    return {"kind": "clouds", "files": files, "clouds": clouds, "timings_s": dict(stages.timings),
            "multiple_scattering_computed": ms_tables.computed_since(mark)}


def bake_sky(request_fields, inputs, *tables):
    """Bake (or find, verified) the sky of ``inputs`` (:func:`..sky.inputs.sky_inputs`);
    ``{"kind", "files", "sky", "timings_s", "multiple_scattering_computed"}``.  ``tables``: the
    driver's multiple-scattering tables (:mod:`.ms_tables`), installed first."""
    started = time.perf_counter()
    mark = ms_tables.computed_mark()
    with paths.cache_root(request_fields.get("cache_dir")):
        install_bakes(tables)
        with _locked("sky", f"sky-{inputs_hash(inputs)}"):
            record = common.jsonable(bake_sky_file(None, inputs=inputs))
        # The EXR, its checksum and the sun lamp values' JSON sidecar, all with the same key.
        files = bake_cache.pack(record["files"], data=not _shared(request_fields))
    return {"kind": "sky", "files": files, "sky": record, "timings_s": {"bake sky": time.perf_counter() - started},
            "multiple_scattering_computed": ms_tables.computed_since(mark)}


def _locate_key(record):
    """This machine's verified copy of a key bake (installed from the driver's plan; baked again
    under its lock if missing or damaged)."""
    with _locked("sky", f"sky-{record['hash']}"):
        return bake_sky_file(None, inputs=record["inputs"])


def install_bakes(bakes):
    """Install the packed files of each bake result into this machine's cache folders."""
    installed = []
    for bake in bakes:
        folder = paths.cache_dir(bake["kind"])
        installed.extend(dict(entry, kind=bake["kind"]) for entry in bake_cache.install(bake["files"], folder))
    return installed


def render_frame(request_fields, frame, threads, *bakes):
    """Render one frame; returns its report record, the report's scene parts and the files.

    ``bakes``: results of :func:`bake_clouds` / :func:`bake_sky` this frame depends on, and the
    driver's multiple-scattering tables (:mod:`.ms_tables`).
    """
    with paths.cache_root(request_fields.get("cache_dir")):
        return _render_frame(request_fields, frame, threads, bakes)


def _render_frame(request_fields, frame, threads, bakes):
    t0 = time.perf_counter()
    installed = install_bakes(bakes)
    mark = ms_tables.computed_mark()
    install_seconds = time.perf_counter() - t0
    with _Staging() as staging:
        stages, request, plan, scene, built = _prepared_scene(request_fields, frame, staging)
        time_lapse = _sequence_sky(scene, frame, bakes)
        # A bake nobody shipped (this frame's own sky) is written under its key's lock; a frame
        # of a sequence's plan bakes nothing (its keys were baked first) or is a night frame.
        with _locked("sky", frame["sky_key"]) if frame["sky_key"] else contextlib.nullcontext():
            if time_lapse is None:
                sky = stages.run("bake sky", bake_sky_stage, scene, _quiet)
            else:
                sky = stages.run("bake sky", lambda: common.jsonable(time_lapse.apply(frame["index"])))
        with _locked("clouds", frame["clouds_key"]):
            clouds = stages.run("bake clouds", bake_clouds_stage, scene, request, _quiet)
        has_clouds = None if request.use_open_file else bool(clouds)
        render_settings = stages.run("setup render", setup_render, scene, request, plan, has_clouds)
        if threads:
            scene.render.threads_mode = "FIXED"
            scene.render.threads = int(threads)
            render_settings["threads"] = int(threads)
        stages.run("render", render, scene, _quiet)
        outputs = stages.run("write outputs", write_outputs, scene, staging, frame["name"],
                             request.save_blend)
        files = {kind: bake_cache.pack([path])[0] for kind, path in outputs.items()}
        if time_lapse is not None:
            time_lapse.close()
    record = {
        "index": frame["index"],
        "name": frame["name"],
        "time": frame.get("time"),
        "sun_elevation_deg": float(scene.skyaddon.sun_elevation_deg),
        "sun_azimuth_deg": float(scene.skyaddon.sun_azimuth_deg),
        "exposure_ev": float(scene.view_settings.exposure),
        "sky": sky,
        "aerial_perspective": render_settings.get("aerial_perspective"),
        "timings_s": dict(stages.timings),
    }
    parts = {
        "scene": {"name": scene.name, "source": plan["source"], **built},
        "render": render_settings,
        "camera": camera_parameters(scene),
        "clouds": clouds,
        "scene_needs": scene_needs_report(scene, sky if "inputs" in sky else None, clouds,
                                          render_settings.get("aerial_perspective")),
    }
    return {"frame": record, "parts": parts, "files": files,
            "bakes_installed": [{k: v for k, v in e.items()} for e in installed],
            "install_bakes_s": install_seconds, "multiple_scattering_computed": ms_tables.computed_since(mark)}


def _sequence_sky(scene, frame, bakes):
    """The replayed plan of a sequence's frame (None for a single frame).

    With tolerance 0 a lit frame bakes its own sky as the serial run does; when the driver shipped
    that bake (frames sharing a sun), the first frame using it reports whether it was baked for this
    run, as the serial run's first use of it does.
    """
    job = frame.get("sky_job")
    if job is None:
        return None
    time_lapse = TimeLapseSky.replay(scene, job, locate=_locate_key)
    shipped = {bake["sky"]["hash"]: bake["sky"] for bake in bakes if bake["kind"] == "sky"}
    key = (frame["sky_key"] or "")[len("sky-"):]
    if time_lapse.exact and frame.get("first_use") and key in shipped:
        time_lapse.reused_cache = bool(shipped[key]["reused_cache"])
    return time_lapse
