"""A time-lapse's skies in Blender: bake only the key elevations, turn and blend them per frame.

:class:`TimeLapseSky` takes the Sun of every frame (elevation, azimuth) and the scene's sky
settings, and on first use bakes what ``kernels.sky_sequence.SkySequence`` asks for: the
key elevations, for the Sun at azimuth 0, through the same cached bake as *Bake Sky*
(:func:`.bake.bake_sky_file`: an EXR per input hash, so a second run re-bakes nothing).
:meth:`TimeLapseSky.apply` then gives one frame its sky:

* a key frame shows its bake, a frame whose elevation was baked before reuses it, and an
  in-between frame shows the geometric interpolation of its two keys
  (``kernels.sky_reuse``), written to one frame file in the cache that each frame
  overwrites;
* the world turns the texture to the frame's azimuth (a Mapping node, :mod:`.world`);
* the sun lamp is computed exactly for the frame's Sun (its transmittance, not interpolated);
* the film exposure follows the frame's sky mean luminance;
* at night (Sun below −18°) nothing is baked: a black sky, the sun lamp off, the exposure of
  the last lit frame (the sky fades to black instead of being exposed up to grey).

A plan made in one process can be replayed in another (a cluster's worker): :meth:`TimeLapseSky.frame_job`
says, as plain data, what frame ``index`` needs (its plan, the records of its key bakes, the exposure a
night frame carries over from the lit frame before it), and :meth:`TimeLapseSky.replay` builds from it,
in a scene built from the same request, the object whose :meth:`~TimeLapseSky.apply` gives that frame
the same sky, lamp and exposure bit for bit.  The bakes themselves can be made elsewhere too: a
``baker`` with ``bake(inputs) -> record`` (and optionally ``prefetch(list of inputs)``, to start several
at once) replaces :func:`.bake.bake_sky_file`.

The sky tolerance (``scene.skyaddon.sky_tolerance``) sets the budget (``kernels.sky_reuse``);
0 (the converged defaults) bakes every lit frame for its own sun exactly as *Bake Sky* does
(cached: a repeated sun is baked once), so such a sequence equals its frames rendered one by one.  Settings for a tolerance > 0 are
chosen for the whole sequence (``kernels.sky_reuse.choose_settings``: bakes × bake time).
"""
import dataclasses
import os
import time

import numpy as np

from ...kernels import common, quality_model, sky_reuse, sky_sequence, solar, spectra
from ...kernels import sky as sky_kernel
from ...kernels.sky import bake as kernel_bake
from .. import convert, paths
from .bake import bake_and_apply_sky, bake_sky_file
from .inputs import WORKING_SPACE, build_model, sky_inputs, texture_size
from .sun import _build_sun, find_sky_sun
from .world import _build_world, _load_image

BAKED_AZIMUTH_DEG = 0.0
FRAME_FILE = "sky-time-lapse-frame-{pid}.exr"


def set_frame_sun(scene, elevation_deg, azimuth_deg=None):
    """Give ``scene`` a frame's Sun (manual; ``azimuth_deg`` None keeps the scene's azimuth)."""
    scene.skyaddon.sun_source = "MANUAL"
    scene.skyaddon.sun_elevation_deg = elevation_deg
    if azimuth_deg is not None:
        scene.skyaddon.sun_azimuth_deg = azimuth_deg % 360.0


def _read_key(path):
    return np.asarray(sky_kernel.read_exr(path), dtype=np.float32)[..., :3]


def _memory_max_bakes(width, height):
    """Key images (and their logarithms) must fit the memory budget: float32 RGB, twice."""
    return max(2, common.memory_limit_bytes() // (width * height * 3 * 4 * 2))


class TimeLapseSky:
    """The skies of frames with Sun ``elevations_deg`` / ``azimuths_deg`` in ``scene``."""

    def __init__(self, scene, elevations_deg, azimuths_deg, progress=None, baker=None):
        self._setup(scene, float(scene.skyaddon.sky_tolerance))
        self.elevations = np.asarray(elevations_deg, dtype=np.float64)
        self.azimuths = np.mod(np.asarray(azimuths_deg, dtype=np.float64), 360.0)
        self.progress = progress
        self.baker = baker
        errors = {"sunset": 0.0, "midday": 0.0, "twilight": 0.0}
        if scene.skyaddon.sky_model == "PHYSICAL" and self.tolerance > 0.0:
            try:
                self.choice = sky_reuse.choose_settings(self.elevations, self.tolerance)
            except ValueError as exc:
                raise ValueError(f"sky_tolerance: {exc}") from None
            errors = self.choice["situation_errors"]
        # Preetham has no measured settings: its budget is the whole tolerance's reuse share.
        self.budgets = sky_reuse.reuse_budgets(self.elevations, self.tolerance, errors)

    @classmethod
    def for_frames(cls, scene, sun_frames, progress=None, baker=None):
        """The sequence of a request's ``sun_frames`` (dicts with ``sun_elevation_deg`` and, optionally,
        ``sun_azimuth_deg``; without it the scene's azimuth), the one way both a serial run and a
        cluster's driver make it."""
        azimuth = float(scene.skyaddon.sun_azimuth_deg)
        return cls(scene, [sun["sun_elevation_deg"] for sun in sun_frames],
                   [sun["sun_azimuth_deg"] if sun.get("sun_azimuth_deg") is not None else azimuth
                    for sun in sun_frames], progress=progress, baker=baker)

    def _setup(self, scene, tolerance, choice=None):
        self.scene = scene
        self.tolerance = tolerance
        self.choice = choice
        self.exact = tolerance == 0.0
        self.records = {}
        self.sequence = None
        self._frames = None
        self.frame_path = None
        self.last_exposure = None
        self.bake_seconds = 0.0
        self.progress = None
        self.baker = None
        self.reused_cache = None       # a replayed exact frame: whether its shipped bake was a cache hit

    # --- the bakes ---------------------------------------------------------------------------
    def _inputs(self, elevation_deg, azimuth_deg=BAKED_AZIMUTH_DEG):
        settings = None if self.choice is None else {
            key: self.choice[key] for key in ("wavelengths", "view_steps", "table", "expected_error",
                                              "multiple_scattering", "orders")}
        return sky_inputs(self.scene, sun_dir=convert.sun_vector(elevation_deg, azimuth_deg),
                          sky_settings=settings if settings else {})

    def _bake_file(self, inputs):
        return bake_sky_file(self.scene, inputs=inputs) if self.baker is None else self.baker.bake(inputs)

    def _prefetch(self, elevations_deg):
        self.baker.prefetch([self._inputs(elevation) for elevation in elevations_deg])

    def _bake(self, elevation_deg):
        record = self._bake_file(self._inputs(elevation_deg))
        self.records[sky_reuse.elevation_key(elevation_deg)] = record
        done = len(self.records)
        if self.progress is not None:
            self.progress(min(1.0, done / max(1, self._expected)), f"key sky {done}: sun {elevation_deg:.3f}°")
        return _read_key(record["image_path"])

    def plan(self):
        """Bake the keys (cached) and fix every frame's plan; idempotent.  Tolerance 0 (exact):
        every lit frame is baked for its own sun when it is shown, as *Bake Sky* does."""
        if self._frames is not None:
            return self._frames
        if self.exact:
            self._frames = [sky_reuse.FramePlan(k, float(e), float(a), "night" if solar.is_night(e) else "bake",
                                                (sky_reuse.elevation_key(e),) if not solar.is_night(e) else ())
                            for k, (e, a) in enumerate(zip(self.elevations, self.azimuths))]
            return self._frames
        width, height = texture_size(self.scene)
        keys = sky_reuse.initial_keys(self.elevations, self.budgets) if np.any(self.budgets > 0) \
            else [k for k in range(self.elevations.size) if not solar.is_night(self.elevations[k])]
        self._expected = len({sky_reuse.elevation_key(self.elevations[k]) for k in keys})
        start = time.perf_counter()
        prefetch = None if self.baker is None or not hasattr(self.baker, "prefetch") else self._prefetch
        self.sequence = sky_sequence.SkySequence(self.elevations, self.azimuths, self.budgets, self._bake,
                                                 max_bakes=_memory_max_bakes(width, height), prefetch=prefetch)
        self.bake_seconds = time.perf_counter() - start
        self._frames = self.sequence.frames
        return self._frames

    # --- a plan made here, replayed elsewhere ------------------------------------------------
    def exact_inputs(self, index):
        """The sky inputs of lit frame ``index`` with tolerance 0: the scene's own, for the frame's Sun
        set as the serial run sets it (:func:`set_frame_sun`); the scene's Sun is restored after."""
        settings = self.scene.skyaddon
        saved = (settings.sun_source, settings.sun_elevation_deg, settings.sun_azimuth_deg)
        try:
            set_frame_sun(self.scene, float(self.elevations[index]), float(self.azimuths[index]))
            return sky_inputs(self.scene)
        finally:
            settings.sun_source, settings.sun_elevation_deg, settings.sun_azimuth_deg = saved

    def frame_exposure(self, index):
        """The film exposure (EV) :meth:`apply` gives lit frame ``index`` (tolerance 0: bakes its sky)."""
        if self.exact:
            return convert.exposure_ev(self._bake_file(self.exact_inputs(index))["mean_luminance_cd_m2"])
        return convert.exposure_ev(self._frame_sky(self.plan()[index])[1])

    def carried_exposure(self, index):
        """The exposure a night frame ``index`` keeps: the last lit frame's before it (None: not a
        night frame, or no lit frame before it, so the scene's own exposure stays)."""
        frames = self.plan()
        if frames[index].kind != "night":
            return None
        lit = [j for j in range(index) if frames[j].kind != "night"]
        return self.frame_exposure(lit[-1]) if lit else None

    def frame_job(self, index):
        """Plain data from which :meth:`replay` gives frame ``index`` the sky :meth:`apply` gives it here."""
        frame = self.plan()[index]
        return common.jsonable({
            "frame": dataclasses.asdict(frame), "tolerance": self.tolerance, "choice": self.choice,
            "records": [] if self.exact else [self.records[key] for key in frame.bakes],
            "carried_exposure_ev": self.carried_exposure(index)})

    @classmethod
    def replay(cls, scene, job, locate=None):
        """The sky of the one frame of :meth:`frame_job` ``job`` in ``scene`` (built from the same request).

        ``locate(record)`` returns this process's copy of a key bake's record (its ``image_path``
        here); by default :func:`.bake.bake_sky_file` for the record's inputs: the verified cache,
        baked again if missing or damaged.  What the report says of the key (its hash, whether this
        run baked it) stays the planning process's.
        """
        self = cls.__new__(cls)
        self._setup(scene, float(job["tolerance"]), job["choice"])
        frame = sky_reuse.FramePlan(**dict(job["frame"], bakes=tuple(job["frame"]["bakes"])))
        self._frames = {frame.index: frame}
        locate = locate or (lambda record: bake_sky_file(scene, inputs=record["inputs"]))
        for key, record in zip(frame.bakes, job["records"]):
            here = locate(record)
            self.records[key] = dict(record, image_path=here["image_path"], sidecar_path=here["sidecar_path"],
                                     files=here["files"])
        self.last_exposure = job["carried_exposure_ev"]
        return self

    def note_applied(self, entry):
        """Count a frame's report entry that another process's replay applied (for :meth:`summary`)."""
        if self.exact and entry.get("kind") == "bake" and entry.get("hash"):
            self.records.setdefault(entry["hash"], entry)

    def _frame_sky(self, frame):
        """(sky image or None for a key's own file, mean luminance in cd·m⁻²) of a lit frame."""
        if frame.kind in ("bake", "reuse"):
            return None, self.records[frame.bakes[0]]["mean_luminance_cd_m2"]
        if self.sequence is not None:
            image = self.sequence.frame_image(frame.index)
        else:
            first, second = (sky_sequence.with_log(_read_key(self.records[key]["image_path"]))
                             for key in frame.bakes)
            image = sky_sequence.interpolate_keys(first, second, frame.t)
        return image, kernel_bake.image_statistics(image, WORKING_SPACE)[0]

    # --- one frame -----------------------------------------------------------------------------
    def apply(self, index):
        """Give frame ``index`` its sky (world, sun lamp, exposure); returns its report entry."""
        scene = self.scene
        frames = self.plan()
        frame = frames[index]
        started = time.perf_counter()
        entry = {"kind": frame.kind, "bakes": [], "rebaked": False, "interpolation_t": frame.t,
                 "predicted_reuse_error": frame.predicted_error, "reuse_budget": frame.budget,
                 "verified_ratio": frame.verified_ratio, "sky_tolerance": self.tolerance,
                 "sky_settings": None if self.choice is None else
                 {key: self.choice[key] for key in ("wavelengths", "view_steps", "table")}}
        sun_obj = find_sky_sun()
        if frame.kind == "night":
            world = _build_world(None)
            scene.world = world
            if sun_obj is not None:
                sun_obj.hide_render = True
                sun_obj.hide_viewport = True
            if self.last_exposure is not None:
                scene.view_settings.exposure = self.last_exposure
            entry.update(night=True, world=world.name, exposure_ev=float(scene.view_settings.exposure),
                         sun={"irradiance_w_m2": 0.0, "visible": False})
            entry["timings_s"] = {"apply_s": time.perf_counter() - started}
            return entry
        if self.exact:
            result = bake_and_apply_sky(scene)     # the scene's sun is this frame's (set by the caller)
            if self.reused_cache is not None:
                result["reused_cache"] = self.reused_cache
            if sun_obj is not None:
                sun_obj.hide_render = sun_obj.hide_viewport = False
            self.last_exposure = result["exposure_ev"]
            self.records.setdefault(result["hash"], result)   # the first use says whether this run baked it
            entry.update(result, kind="bake", bakes=[result["hash"]], rebaked=not result["reused_cache"],
                         night=False, rotation_z_rad=0.0)
            entry["timings_s"] = dict(result["timings_s"], apply_s=time.perf_counter() - started)
            return entry
        records = [self.records[key] for key in frame.bakes]
        entry["bakes"] = [record["hash"] for record in records]
        entry["inputs"] = records[0]["inputs"]
        entry["rebaked"] = frame.kind == "bake" and not records[0]["reused_cache"]
        image, mean_luminance = self._frame_sky(frame)
        if image is None:
            path = records[0]["image_path"]
        else:
            if self.frame_path is None:
                self.frame_path = os.path.join(paths.cache_dir("sky"), FRAME_FILE.format(pid=os.getpid()))
            sky_kernel.write_exr(self.frame_path, image)
            path = self.frame_path
        rotation = sky_reuse.rotation_z_rad(frame.azimuth_deg, BAKED_AZIMUTH_DEG)
        world = _build_world(_load_image(path, WORKING_SPACE), rotation)
        if scene.world is not None and scene.world != world:
            scene.world.use_fake_user = True
        scene.world = world
        sun = self._sun_lamp(frame.elevation_deg, frame.azimuth_deg)
        sun_obj = _build_sun(scene, sun)
        sun_obj.hide_render = False
        sun_obj.hide_viewport = False
        exposure = convert.exposure_ev(mean_luminance)
        scene.view_settings.exposure = exposure
        self.last_exposure = exposure
        scene.skyaddon.sky_baked_hash = ""        # the frame's sky is not one bake of the panel's inputs
        entry.update(night=False, image_path=path, world=world.name, rotation_z_rad=rotation, sun=sun,
                     mean_luminance_cd_m2=float(mean_luminance), exposure_ev=exposure)
        entry["timings_s"] = {"apply_s": time.perf_counter() - started}
        return entry

    def _sun_lamp(self, elevation_deg, azimuth_deg):
        """The sun lamp of the frame's own Sun (transmittance along its own path)."""
        inputs = self._inputs(elevation_deg, azimuth_deg)
        settings = inputs.get("sky_settings")
        wavelengths = quality_model.SkySettings(settings["wavelengths"], settings["view_steps"], settings["table"]) \
            .bake_arguments()["wavelengths"] if settings else \
            spectra.default_wavelengths_nm(kernel_bake.DEFAULT_WAVELENGTH_COUNT)
        model = sky_kernel.as_sky_model(build_model(inputs))   # every species: the lamp is exact
        lamp = model.sun_lamp(np.asarray(inputs["sun_direction"]), wavelengths, WORKING_SPACE,
                              altitude_m=inputs["altitude_m"])
        return lamp.to_dict()

    def summary(self):
        frames = self.plan()
        kinds = {kind: sum(f.kind == kind for f in frames) for kind in ("bake", "reuse", "interpolate", "night")}
        keys = [f.index for f in frames if f.kind == "bake"] if self.exact else self.sequence.initial_keys
        return {"frames": len(frames), **kinds, "sky_bakes": len(self.records),
                "rebaked": sum(not r["reused_cache"] for r in self.records.values()),
                "model_keys": len({sky_reuse.elevation_key(self.elevations[k]) for k in keys}),
                "bake_s": self.bake_seconds, "sky_tolerance": self.tolerance,
                "sky_settings": None if self.choice is None else
                {key: self.choice[key] for key in ("wavelengths", "view_steps", "table", "predicted_bakes")}}

    def close(self):
        """Remove the frame file (the key bakes stay in the cache)."""
        if self.frame_path and os.path.exists(self.frame_path):
            os.remove(self.frame_path)
