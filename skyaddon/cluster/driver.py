"""``python -m skyaddon render ... --cluster ADDRESS``: one task per frame on a Ray cluster.

1. The request is validated here exactly as a serial run validates it (same errors, before
   any cluster starts), and split into frames named as the serial run names them.
2. ``--resume``: frames whose outputs are intact and whose request hash matches the previous
   ``<name>.json`` are skipped (:func:`.plan.resumable`).
3. The scene is built once here and the skies are planned on it with the serial run's own plan
   (:mod:`.sky_plan`): a sequence's key skies are baked first, each by a task of its own, and
   every frame task gets its part of the plan (which keys, the interpolation weight, the
   exposure a night frame carries over); with tolerance 0, frames whose sky inputs hash the same
   share one sky bake.  The clouds (the same for every frame) are baked once.  Each such bake is
   a task that the frames needing it wait for (bake first), and its files reach the other
   workers through the object store (:mod:`.bake_cache`).  A bake needed by one frame only is
   baked by that frame's task.  The multiple-scattering tables those bakes and the frames' aerial
   perspective read are computed here, once each, before the bakes are submitted, and shipped
   the same way (:mod:`.ms_tables`).
4. Each frame is a task (:func:`.frame_task.render_frame`).  Its images come back as bytes
   with their SHA-256, are checked, and are written into ``--out`` atomically by this
   process; after every frame the report ``<name>.json`` is rewritten (``"complete":
   false`` until the last), so an interrupted job can resume.  One progress line per
   finished frame with the overall ETA.
5. A frame that failed :data:`.engine.ATTEMPTS` times is reported with its error while the
   others complete; the exit status is then 1.

So a sequence renders the serial sequence's frames, pixel for pixel, and its report has the
serial report's ``time_lapse`` and, per frame, the same sky entry (kind, keys, re-baked or not).

The report has the serial report's keys, plus per frame ``status``, ``request_hash``,
``outputs_sha256``, ``worker`` (host, pid, Ray node and worker ids), ``attempts`` (every
start, including those of killed workers) and ``cluster_timings_s``; and ``cluster``.
"""
import dataclasses
import datetime
import hashlib
import os
import sys
import time

import bpy

from ... import kernels
from ...kernels import common
from .. import paths, pipeline
from ..pipeline.outputs import _addon_version
from . import bake_cache, engine, ms_tables, plan, sky_plan
from .progress import Progress

ADDON_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.realpath(__file__))))


class ClusterError(pipeline.PipelineError):
    """A cluster option or connection problem (one line naming the option)."""


def _stderr(line):
    print(line, file=sys.stderr, flush=True)


def _suns(request):
    """(elevation, azimuth or None, time or None) of every frame of a sweep or a time-lapse."""
    return [(frame["sun_elevation_deg"], frame.get("sun_azimuth_deg"), frame.get("time"))
            for frame in request.sun_frames]


def _open_file_request(request):
    """A request on the open .blend names the file, so the workers can open it too."""
    if not request.use_open_file or request.blend_path:
        return request
    if not bpy.data.filepath:
        raise ClusterError("--cluster: the open file was never saved; save it or pass --blend FILE")
    if bpy.data.is_dirty:
        raise ClusterError("--cluster: the open file has unsaved changes; save it or pass --blend FILE")
    return dataclasses.replace(request, blend_path=bpy.data.filepath)


def _task_memory_bytes(validated):
    return engine.BASE_TASK_BYTES + validated["width"] * validated["height"] * pipeline.RENDER_BYTES_PER_PIXEL


def run(request, *, cluster="local", workers=None, threads=1, resume=False, tasks_per_worker=None, log=_stderr):
    """Render ``request`` on a cluster; returns the report (also written as ``<name>.json``).

    Raises :class:`pipeline.PipelineError` for bad input or a cluster that cannot be used;
    frames that fail are in the report (``status`` "failed") and in ``cluster.frames_failed``.
    """
    started = time.perf_counter()
    if workers is not None and cluster != "local":
        raise ClusterError("--workers: only with --cluster local (a running cluster has its own workers)")
    if os.path.basename(sys.executable).lower().startswith("blender"):
        raise ClusterError("--cluster: run it with `python -m skyaddon` (the bpy module): Ray's workers are "
                           "Python processes, not Blender")
    request = _open_file_request(request)
    validated = pipeline.validate(request)
    basename, out_dir = validated["basename"], validated["out_dir"]
    json_path = os.path.join(out_dir, basename + ".json")
    frames = plan.frames_for(basename, _suns(request))
    fields = common.jsonable(dataclasses.asdict(request))
    versions = {"skyaddon": _addon_version(), "kernels": kernels.KERNEL_VERSION}
    inputs = {"blend_sha256": plan.file_sha256(request.blend_path)} if request.use_open_file else {}
    hashes = [plan.request_hash(fields, frame, versions, inputs) for frame in frames]
    previous = plan.read_report(json_path) if resume else None
    skipped = plan.resumable(previous, frames, hashes)
    to_render = [frame for frame in frames if frame.index not in skipped]

    records = {index: dict(record, resumed=True) for index, record in skipped.items()}
    parts = {key: previous.get(key) for key in ("scene", "render", "camera", "clouds", "scene_needs")} \
        if skipped else {}
    parts_index = min(skipped) if skipped else None
    cluster_info = {"engine": "ray", "address": cluster, "frames_skipped": len(skipped)}
    bakes_info = []
    tables_info = []      # the multiple-scattering tables the driver computed or found (ms_tables)
    # A sequence's summary (the serial report's "time_lapse"); the previous one if nothing renders.
    time_lapse = {"summary": previous.get("time_lapse") if skipped and previous else None}
    if skipped:
        log(f"skyaddon: --resume: {len(skipped)} of {len(frames)} frames are intact, skipped")

    def report(complete):
        done = [records[i] for i in sorted(records)]
        stage_totals = {}
        for record in done:
            if record.get("status") == "done" and not record.get("resumed"):
                for stage, seconds in record.get("timings_s", {}).items():
                    stage_totals[stage] = stage_totals.get(stage, 0.0) + seconds
        stage_totals["total"] = time.perf_counter() - started
        outputs = [path for record in done if record.get("status") == "done"
                   for path in record.get("outputs", {}).values()]
        return {
            "skyaddon": versions["skyaddon"],
            "blender": bpy.app.version_string,
            "created_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "command": list(request.argv),
            "request": fields,
            **{key: parts.get(key) for key in ("scene", "render", "camera", "clouds", "scene_needs")},
            "time_lapse": time_lapse["summary"],
            "frames": done,
            "timings_s": stage_totals,
            "outputs": outputs + [json_path],
            "cluster": dict(cluster_info, bakes=bakes_info, multiple_scattering_tables=tables_info,
                            frames_failed=sum(1 for r in done if r.get("status") == "failed"),
                            frames_rendered=sum(1 for r in done if r.get("status") == "done"
                                                and not r.get("resumed"))),
            "complete": complete,
        }

    if to_render:
        memory_bytes = _task_memory_bytes(validated)
        scene, built = pipeline.build(request, validated)     # the plan's scene, as serially
        try:
            with paths.cache_root(request.cache_dir), \
                    engine.Cluster(cluster, workers=workers, threads=threads, addon_root=ADDON_ROOT,
                                   tasks_per_worker=tasks_per_worker) as connection:
                cluster_info.update(connection.describe())
                largest = connection.largest_node_memory_bytes()
                if largest and memory_bytes > largest:
                    raise ClusterError(f"--width/--height: a frame needs about {memory_bytes} bytes, more than "
                                       f"the largest node's {int(largest)} bytes of task memory")
                sequence = _render(connection, request, validated, fields, scene, bool(request.clouds and built["clouds"]),
                                   frames, to_render, hashes, memory_bytes, records, parts, bakes_info, tables_info, log,
                                   lambda: report(False), json_path, parts_index, inputs)
                if sequence is not None:
                    for index in sorted(records):
                        if records[index].get("status") == "done":
                            sequence.note_applied(records[index]["sky"])
                    time_lapse["summary"] = dict(sequence.summary(), place=request.place)
                cluster_info.update(connection.describe())
        except engine.EngineError as exc:
            raise ClusterError(str(exc)) from None
    final = report(True)
    common.write_json_atomic(json_path, final)
    failed = final["cluster"]["frames_failed"]
    log(f"skyaddon: done in {final['timings_s']['total']:.1f} s: {len(frames) - failed} of {len(frames)} frames "
        f"({final['cluster']['frames_rendered']} rendered, {len(skipped)} skipped, {failed} failed): {json_path}")
    return final


def _render(connection, request, validated, fields, scene, has_clouds, all_frames, frames, hashes, memory_bytes,
            records, parts, bakes_info, tables_info, log, partial_report, json_path, parts_index, inputs):
    """Submit the bakes and frames, collect them as they finish, write their files; returns the
    sequence's :class:`..sky.time_lapse.TimeLapseSky` (None for a single frame).  ``inputs``: the
    input files' hashes (``blend_sha256``), which every task checks its copy against."""
    clouds_key = "clouds-" + plan.request_hash(fields, plan.Frame(0, ""), {}, {})[:16]
    bake_refs, labels = {}, {}
    if has_clouds and len(frames) > 1:
        first = dict(frames[0].to_dict(), clouds_key=clouds_key, **inputs)
        bake_refs["clouds"] = connection.submit("bake_clouds", "bake clouds", fields, first, memory_bytes=memory_bytes)
        labels["clouds"] = "bake clouds"
    tables = ms_tables.Tables(connection, scene, shared=bool(request.cache_dir), entries=tables_info)
    baker = sky_plan.TaskBaker(connection, fields, memory_bytes, tables)
    sequence, skies = sky_plan.plan_skies(scene, request, all_frames, frames, baker, log)
    for digest, ref in baker.refs.items():
        bake_refs[f"sky-{digest}"], labels[f"sky-{digest}"] = ref, baker.labels.get(digest)
    frame_refs = {}
    submitted = {}
    for frame in frames:
        extra, sky_refs = skies[frame.index]
        frame_dict = dict(frame.to_dict(), save_blend=bool(request.save_blend and frame.index == 0),
                          clouds_key=clouds_key, **inputs, **extra)
        needs = ([bake_refs["clouds"]] if "clouds" in bake_refs else []) + sky_refs + tables.all_refs()
        ref = connection.submit("render_frame", frame.name, fields, frame_dict, connection.threads, *needs,
                                memory_bytes=memory_bytes)
        frame_refs[ref] = frame
        submitted[frame.index] = time.time()
    progress = Progress(len(frames), log)
    out_dir = validated["out_dir"]
    for ref, result, error in connection.results(list(frame_refs)):
        frame = frame_refs[ref]
        finished = time.time()
        if error is not None:
            records[frame.index] = {"index": frame.index, "name": frame.name, "status": "failed", "error": error,
                                    "request_hash": hashes[frame.index]}
            progress.frame_finished(frame.name, None, 0.0, error=error)
        else:
            t0 = time.perf_counter()
            try:
                outputs, digests = _write_files(result["files"], out_dir, frame.name, validated["save_blend"])
            except (OSError, bake_cache.BakeTransferError) as exc:
                error = f"write outputs: {' '.join(str(exc).split())}"
                records[frame.index] = {"index": frame.index, "name": frame.name, "status": "failed",
                                        "error": error, "request_hash": hashes[frame.index]}
                progress.frame_finished(frame.name, None, 0.0, error=error)
            else:
                write_seconds = time.perf_counter() - t0
                worker = result["worker"]
                record = dict(result["frame"], status="done", request_hash=hashes[frame.index], outputs=outputs,
                              outputs_sha256=digests, worker=worker)
                record["cluster_timings_s"] = {
                    "wall": finished - submitted[frame.index],
                    "task": result["worker_timings_s"]["task"],
                    "load_addon": result["worker_timings_s"]["load_addon"],
                    "install_bakes": result["install_bakes_s"],
                    "stages": sum(result["frame"]["timings_s"].values()),
                    "write_outputs": write_seconds,
                }
                record["multiple_scattering_computed"] = result["multiple_scattering_computed"]
                records[frame.index] = record
                if parts_index is None or frame.index < parts_index:
                    parts.update(result["parts"])
                    parts_index = frame.index
                progress.frame_finished(frame.name, f"{worker['host']}:{worker['pid']}",
                                        record["cluster_timings_s"]["task"])
        common.write_json_atomic(json_path, partial_report())
    attempts = connection.attempts()
    for frame in frames:
        record = records[frame.index]
        events = sorted(attempts.get(frame.name, []), key=lambda e: e["started_unix_s"])
        record["attempts"] = [{"worker": e["worker"], "started_utc": _utc(e["started_unix_s"])} for e in events]
        timings = record.get("cluster_timings_s")
        if timings is not None and events:
            # Waiting for a free worker (and for the bakes) is not overhead; the rest is.
            timings["queued"] = max(0.0, events[-1]["started_unix_s"] - submitted[frame.index])
            timings["overhead"] = max(0.0, timings["wall"] - timings["queued"] - timings["stages"])
    for name, ref in bake_refs.items():
        try:
            result = connection.ray.get(ref)
        except connection.ray.exceptions.RayError as exc:
            bakes_info.append({"bake": name, "error": engine.error_line(connection.ray, exc)})
            continue
        files = [{k: f[k] for k in ("name", "sha256", "size")} for f in result["files"]]
        if labels[name] is None:      # found in this machine's cache, shipped from here: no task
            bakes_info.append({"bake": name, "kind": result["kind"], "found_in_cache": True, "files": files})
            continue
        bakes_info.append({"bake": name, "kind": result["kind"], "worker": result["worker"], "files": files,
                           "timings_s": result["timings_s"], "attempts": len(attempts.get(labels[name], [])),
                           "multiple_scattering_computed": result.get("multiple_scattering_computed", [])})
    return sequence


def _utc(unix_s):
    return datetime.datetime.fromtimestamp(unix_s, datetime.timezone.utc).isoformat(timespec="milliseconds")


def _write_files(files, out_dir, name, save_blend_target):
    """Write a frame's returned files atomically; returns (paths, sha256 by kind)."""
    outputs, digests = {}, {}
    for kind, entry in files.items():
        if hashlib.sha256(entry["data"]).hexdigest() != entry["sha256"]:
            raise bake_cache.BakeTransferError(f"{name}.{kind}: received bytes do not match their SHA-256")
        path = save_blend_target if kind == "blend" else os.path.join(out_dir, f"{name}.{kind}")
        common.write_bytes_atomic(path, entry["data"])
        outputs[kind] = path
        digests[kind] = entry["sha256"]
    return outputs, digests
