"""Cache of the multiple-scattering tables: in memory, and on disk in a folder the caller names.

The key is a SHA-256 content hash of everything the tables depend on (the optics arrays:
radii, density layers, coefficients, phases, solar spectrum, ground albedo, wavelengths;
the method's settings; the sun LUT's size; :data:`FORMAT_VERSION`), so a changed preset,
slider or wavelength set never reuses stale tables, and an unchanged one never recomputes.

On disk each entry is one ``ms-<key>.npz`` (NumPy's zip of arrays, no pickles) written
atomically (:func:`kernels.common.write_bytes_atomic`).  It stores its own
key and a SHA-256 checksum of its arrays; a file is used only if it loads, its key
matches and the checksum of what was read matches the stored one.  Anything else (a
truncated file, bit rot, an old format) is ignored and recomputed, and the bad file is
replaced by the new one.
"""
import collections
import hashlib
import io
import json
import os
import threading
import zipfile

import numpy as np

from .. import common

FORMAT_VERSION = 3
MEMORY_ENTRIES = 4

_MEMORY = collections.OrderedDict()
_LOCK = threading.Lock()


def content_key(optics, settings, extra=()):
    """Hex SHA-256 of the optics arrays, the settings (a JSON-able dict) and ``extra``."""
    digest = hashlib.sha256()
    digest.update(json.dumps({"format": FORMAT_VERSION, "settings": settings, "extra": list(extra),
                              "radii": [optics.planet_radius_m, optics.top_radius_m],
                              "phases": [p.to_dict() for p in optics.phases]},
                             sort_keys=True, default=float).encode())
    for array in (optics.wavelengths_nm, optics.layers, optics.layer_counts, optics.extinction_per_m,
                  optics.scattering_per_m, optics.scattering_species, optics.solar_irradiance_w_m2_nm,
                  _albedo(optics)):
        value = np.ascontiguousarray(array)
        digest.update(str(value.dtype).encode() + str(value.shape).encode())
        digest.update(value.tobytes())
    return digest.hexdigest()


def _albedo(optics):
    from .ms_transport import ground_albedo_spectrum

    return ground_albedo_spectrum(optics)


def _checksum(arrays):
    digest = hashlib.sha256()
    for name in sorted(arrays):
        value = np.ascontiguousarray(arrays[name])
        digest.update(name.encode() + str(value.dtype).encode() + str(value.shape).encode())
        digest.update(value.tobytes())
    return digest.hexdigest()


def path_for(cache_dir, key):
    return os.path.join(cache_dir, f"ms-{key}.npz")


def read(cache_dir, key):
    """The arrays stored under ``key`` (dict), or None if absent or not verified."""
    path = path_for(cache_dir, key)
    if not os.path.isfile(path):
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {name: np.array(data[name]) for name in data.files}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None
    stored_key = str(arrays.pop("__key__", ""))
    stored_sum = str(arrays.pop("__checksum__", ""))
    if stored_key != key or stored_sum != _checksum(arrays):
        return None
    return arrays


def write(cache_dir, key, arrays):
    """Store ``arrays`` (dict of ndarrays) under ``key``, atomically; returns the path."""
    os.makedirs(cache_dir, exist_ok=True)
    payload = dict(arrays)
    payload["__key__"] = np.array(key)
    payload["__checksum__"] = np.array(_checksum(arrays))
    buffer = io.BytesIO()
    np.savez(buffer, **payload)
    return common.write_bytes_atomic(path_for(cache_dir, key), buffer.getvalue())


def memory_get(key):
    with _LOCK:
        if key in _MEMORY:
            _MEMORY.move_to_end(key)
            return _MEMORY[key]
    return None


def memory_put(key, value):
    with _LOCK:
        _MEMORY[key] = value
        _MEMORY.move_to_end(key)
        while len(_MEMORY) > MEMORY_ENTRIES:
            _MEMORY.popitem(last=False)


def clear_memory():
    with _LOCK:
        _MEMORY.clear()
