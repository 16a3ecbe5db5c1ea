"""The skies of a distributed render, planned by the driver with the serial run's own plan.

* A single frame: its task bakes its own sky (or finds it in the cache) under its inputs hash's
  lock, as before.
* A sequence (a sweep or a time-lapse): the driver makes, on the scene it built from the request,
  the object the serial run makes (:meth:`..sky.time_lapse.TimeLapseSky.for_frames`), with a
  :class:`TaskBaker`: each bake the plan asks for is a task of its own (bake first), submitted
  once per inputs hash (so no two workers ever bake it), several at once where the plan knows
  them ahead (each round of key frames, ``kernels.sky_sequence.SkySequence``'s ``prefetch``); a
  bake the driver's cache already holds, verified, is shipped from there (``ray.put``) and
  bakes nothing (a re-run, ``--resume``).
  Its files come back through the object store (or stay in the shared ``--cache`` folder), are
  installed into the driver's cache under the key's lock and verified
  (:mod:`.bake_cache`, :func:`..sky.bake_sky_file`), and the plan reads the images there: the
  same key frames, the same checks of the model against the bakes, the same interpolation
  weights as serially.  Each frame task gets its part of the plan
  (:meth:`~..sky.time_lapse.TimeLapseSky.frame_job`) with the bake tasks of its keys as
  dependencies, and replays it (:mod:`.frame_task`).
* With tolerance 0 every lit frame is baked for its own Sun, as serially: a Sun shared by several
  frames is baked first by a task of its own; so is the sky of the lit frame before a night,
  whose exposure the night frames keep (computed here, in the plan:
  :meth:`~..sky.time_lapse.TimeLapseSky.carried_exposure`).

No Ray here but through :mod:`.engine`'s connection.
"""

from ...kernels import common
from .. import paths
from ..pipeline import PipelineError
from ..pipeline.run import _progress_printer
from ..sky import bake_sky_file, inputs_hash, sky_inputs
from ..sky.time_lapse import TimeLapseSky
from . import bake_cache, engine


class TaskBaker:
    """Sky bakes as cluster tasks, for :class:`..sky.time_lapse.TimeLapseSky` (``baker``)."""

    def __init__(self, connection, fields, memory_bytes, tables):
        self.connection = connection
        self.tables = tables   # .ms_tables.Tables: the multiple-scattering tables each bake reads
        self.fields = fields
        self.memory_bytes = memory_bytes
        self.refs = {}       # inputs hash → ObjectRef of its bake (a task's result, or put from here)
        self.labels = {}     # inputs hash → task label (the ledger's name of its attempts)
        self.found = {}      # inputs hash → record of a bake found in this machine's cache

    def prefetch(self, inputs_list):
        """Submit the bake of each inputs not submitted or found yet (returns at once)."""
        for inputs in inputs_list:
            digest = inputs_hash(inputs)
            if digest in self.refs:
                continue
            tables = self.tables.for_inputs(inputs)     # computed here first, once per content hash
            with bake_cache.locked(paths.cache_dir("sky"), f"sky-{digest}"):
                found = bake_sky_file(None, inputs=inputs, find_only=True)
            if found is not None:
                self.found[digest] = found
                self.refs[digest] = self.connection.ray.put({
                    "kind": "sky", "sky": common.jsonable(found),
                    "files": bake_cache.pack(found["files"], data=not self.fields.get("cache_dir"))})
                continue
            self.labels[digest] = f"bake sky {digest}"
            self.refs[digest] = self.connection.submit("bake_sky", self.labels[digest], self.fields, inputs,
                                                       *tables,
                                                       memory_bytes=self.memory_bytes)

    def bake(self, inputs):
        """The bake record of ``inputs`` with this machine's verified copy of its files (waits for the task)."""
        self.prefetch([inputs])
        digest = inputs_hash(inputs)
        if digest in self.found:
            return self.found[digest]
        ray = self.connection.ray
        try:
            result = ray.get(self.refs[digest])
        except ray.exceptions.RayError as exc:
            raise PipelineError(f"bake sky: {engine.error_line(ray, exc)}") from None
        folder = paths.cache_dir("sky")
        try:
            bake_cache.install(result["files"], folder)
        except bake_cache.BakeTransferError as exc:
            raise PipelineError(f"bake sky: {exc}") from None
        with bake_cache.locked(folder, f"sky-{digest}"):
            here = bake_sky_file(None, inputs=inputs)
        shipped = result["sky"]
        # Whether this run baked it, and how long it took, are the task's.
        return dict(here, reused_cache=shipped["reused_cache"], cache_note=shipped["cache_note"],
                    timings_s=shipped["timings_s"])


def plan_skies(scene, request, frames, to_render, baker, log):
    """``(sequence, {frame index: (frame fields, sky bake refs)})`` for the frames ``to_render``.

    ``sequence`` is the :class:`TimeLapseSky` (None for a single frame); the frame fields are
    ``sky_key`` (the lock of a sky the frame task may bake itself, None when it bakes none),
    ``sky_job`` (the frame's part of the plan) and ``first_use`` (tolerance 0: the first frame
    using a shipped bake reports whether this run baked it).
    """
    if len(frames) == 1:
        inputs = sky_inputs(scene)
        baker.tables.for_inputs(inputs)      # its own bake and aerial perspective read them
        return None, {frames[0].index: ({"sky_key": f"sky-{inputs_hash(inputs)}"}, [])}
    sequence = TimeLapseSky.for_frames(scene, request.sun_frames, progress=_progress_printer(log, "sky"),
                                       baker=baker)
    # A replayed frame bakes no sky: its aerial perspective keeps the built scene's species.
    baker.tables.aerial_from_bake = sequence.exact
    plans = sequence.plan()     # tolerance > 0: bakes the key frames (tasks), checks the model against them
    keys = {}
    if sequence.exact:
        inputs = {f.index: sequence.exact_inputs(f.index) for f in to_render if plans[f.index].kind != "night"}
        keys = {index: inputs_hash(value) for index, value in inputs.items()}
        for value in inputs.values():
            baker.tables.for_inputs(value)       # a frame baking its own sky reads them too
        users = {}
        for index in sorted(keys):
            users.setdefault(keys[index], []).append(index)
        baker.prefetch([inputs[sharing[0]] for sharing in users.values() if len(sharing) > 1])
    jobs = {f.index: sequence.frame_job(f.index) for f in to_render}   # waits for the bakes of carried exposures
    first_users = set()
    seen = set()
    for index in sorted(keys):
        if keys[index] not in seen:
            seen.add(keys[index])
            first_users.add(index)
    result = {}
    for frame in to_render:
        job = jobs[frame.index]
        if sequence.exact:
            digest = keys.get(frame.index)
            refs = [baker.refs[digest]] if digest in baker.refs else []
        else:
            digest, refs = None, [baker.refs[record["hash"]] for record in job["records"]]
        result[frame.index] = ({"sky_key": f"sky-{digest}" if digest else None, "sky_job": job,
                                "first_use": frame.index in first_users}, refs)
    return sequence, result
