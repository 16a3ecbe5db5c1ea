"""The multiple-scattering tables of a distributed render: computed once, by the driver, and shipped.

A sky bake and a frame's aerial perspective both read the sky's multiple-scattering tables
(:func:`kernels.sky.multiple_scattering.tables`: per atmosphere, wavelength set and method, about
50–75 MB and tens of CPU seconds for the default accurate method).  Their disk cache
(``paths.cache_dir("sky-tables")``, ``ms-<content hash>.npz``, :mod:`kernels.sky.ms_cache`) is a
machine's own, so without this every worker process of a fresh machine computed them itself,
several at the same moment, before its first bake or frame.

:class:`Tables` computes, in the driver and before any task that reads them is submitted, the
tables of each sky the plan bakes (:meth:`Tables.for_inputs`, with the inputs the bake tasks and
frame tasks get):

* the sky bake's: the model of :func:`..sky.inputs.kernel_call` (the neglected species at density
  0), its wavelengths (the kernel's 32 by default), the sun's column LUT at the kernel's default
  size, its multiple-scattering setting;
* the aerial perspective's (when the request's mode is not Off on a physical sky):
  :func:`..aerial.scene.scene_atmosphere`'s model and setting, on
  :data:`..aerial.scene.WAVELENGTH_COUNT` wavelengths.  Its atmosphere leaves out the species
  of the scene's last baked sky record: a frame that bakes its own sky (a single frame, tolerance
  0) has that bake's record; a replayed frame of a sequence's plan bakes none and keeps the
  built scene's record (``aerial_from_bake`` False: the species of the driver's built scene).

Each table is computed once per content hash (:func:`kernels.sky.multiple_scattering.table_key`),
under that key's lock in the driver's cache (:func:`.bake_cache.locked`), or found there verified
(the ``.npz`` holds its key and a checksum of its arrays, :func:`kernels.sky.ms_cache.read`), and
is put into the object store once as a packed bake (:func:`.bake_cache.pack`; with ``--cache``
only its name and SHA-256: every worker reads that folder).  Every task that may read it gets it
as a dependency and installs it into its machine's ``sky-tables`` folder under the lock, verified
(:func:`.bake_cache.install`), before it runs, so the kernel finds it there and computes nothing.

A table the driver did not foresee (another kind of use) is still computed by the worker that
needs it, as serially: written atomically and reused only when verified (kernels.sky.ms_cache), so
two processes of one machine computing it at once both write a correct file.  :func:`computed_since`
tells a task which tables it computed itself (the report's ``multiple_scattering_computed``,
from :data:`kernels.sky.multiple_scattering.COMPUTED`: none in a planned job).
"""
import time

from ...kernels import spectra
from ...kernels.sky import bake as sky_bake_kernel
from ...kernels.sky import multiple_scattering as ms
from ...kernels.sky import ms_cache, optical_depth
from ...kernels.sky.optics import build_optics
from .. import paths
from ..sky import baked_sky_record, inputs_hash, sky_inputs
from ..sky.inputs import build_model, kernel_call, multiple_scattering_setting
from . import bake_cache

KIND = "sky-tables"
BACKEND = "auto"          # the sky bake's and the aerial perspective's default


def _folder():
    return paths.cache_dir(KIND)


def _aerial_may_run(scene):
    settings = scene.skyaddon
    return settings.sky_model == "PHYSICAL" and settings.aerial_perspective != "OFF"


class Tables:
    """The job's multiple-scattering tables, each computed (or found) once and put once."""

    def __init__(self, connection, scene, shared, entries=None):
        self.connection = connection
        self.shared = shared          # --cache: the workers read the driver's folder
        scene_inputs = sky_inputs(scene)
        self.aerial = None
        self.aerial_from_bake = True  # False for a replayed sequence (set by the sky plan)
        record = baked_sky_record(scene)
        self.scene_neglected = list((record or {}).get("neglected_species") or [])
        if _aerial_may_run(scene):
            from ..aerial.scene import WAVELENGTH_COUNT
            self.aerial = (build_model(scene_inputs), multiple_scattering_setting(scene_inputs),
                           spectra.default_wavelengths_nm(WAVELENGTH_COUNT))
        self.refs = {}                # table key → ObjectRef of its packed file
        self.entries = [] if entries is None else entries   # the report's cluster.multiple_scattering_tables
        self._by_inputs = {}          # (sky inputs hash, aerial_from_bake) → [table keys]

    def _ensure(self, model, wavelengths_nm, setting, use):
        """Compute or find the table, put it once; its key (None when the setting is "off")."""
        settings = ms.settings_from(setting)
        if settings.method == "off":
            return None
        optics = build_optics(model, wavelengths_nm)
        lut = optical_depth.column_lut(optics, optical_depth.DEFAULT_LUT_SIZE, optical_depth.DEFAULT_LUT_STEPS,
                                       BACKEND)
        key = ms.table_key(optics, settings, lut, BACKEND)
        if key in self.refs:
            entry = next(e for e in self.entries if e["key"] == key)
            if use not in entry["uses"]:
                entry["uses"].append(use)
            return key
        folder = _folder()
        started = time.perf_counter()
        with bake_cache.locked(folder, f"ms-{key}"):
            found = ms_cache.read(folder, key) is not None
            if not found:
                ms.tables(optics, settings, lut, backend=BACKEND, cache_dir=folder)
            packed = bake_cache.pack([ms_cache.path_for(folder, key)], data=not self.shared)
        self.refs[key] = self.connection.ray.put({"kind": KIND, "files": packed})
        self.entries.append({"key": key, "uses": [use], "method": settings.method, "found_in_cache": found,
                             "bytes": packed[0]["size"], "seconds": time.perf_counter() - started})
        return key

    def for_inputs(self, inputs):
        """The refs of the tables a bake or a frame of the sky ``inputs`` reads (computed here first)."""
        digest = (inputs_hash(inputs), self.aerial_from_bake)
        if digest not in self._by_inputs:
            keys = []
            if inputs.get("model") == "PHYSICAL":
                call = kernel_call(inputs)
                wavelengths = call.kwargs.get("wavelengths")
                if wavelengths is None:
                    wavelengths = spectra.default_wavelengths_nm(sky_bake_kernel.DEFAULT_WAVELENGTH_COUNT)
                keys.append(self._ensure(call.model, wavelengths, call.kwargs.get("multiple_scattering"), "sky"))
                if self.aerial is not None:
                    model, setting, aerial_wavelengths = self.aerial
                    neglected = call.neglected if self.aerial_from_bake else self.scene_neglected
                    if neglected:
                        model = model.with_density_multipliers({name: 0.0 for name in neglected})
                    keys.append(self._ensure(model, aerial_wavelengths, setting, "aerial perspective"))
            self._by_inputs[digest] = [key for key in keys if key is not None]
        return [self.refs[key] for key in self._by_inputs[digest]]

    def all_refs(self):
        return list(self.refs.values())


def computed_mark():
    """A mark for :func:`computed_since`: how many tables this process has computed so far."""
    return len(ms.COMPUTED)


def computed_since(mark):
    """The keys of the tables this process computed since ``mark`` (found in no cache)."""
    return list(ms.COMPUTED[mark:])
