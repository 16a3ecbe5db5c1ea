"""Helpers every part of skyaddon shares, each defined once: where the presets and the
kernels' data live, the atomic file writer, JSON conversion, the memory budget and the
validators of single values.

* :func:`preset_root` / :func:`preset_dir` / :func:`preset_path` / :func:`find_preset` /
  :func:`preset_name` (plain names only, never a path) — ``presets/`` next to
  ``kernels/`` (the repository root, and likewise the root of the installed extension,
  whose zip holds ``kernels/``, ``presets/`` and ``skyaddon/`` side by side);
  :data:`DATA_DIR` — ``kernels/data`` (tabulated spectra, measured error tables).
* :func:`atomic_target`, :func:`write_bytes_atomic`, :func:`write_text_atomic`,
  :func:`write_json_atomic` — a file appears complete or not at all: it is written
  under a temporary name in the destination folder, flushed to disk (``fsync``), given
  normal permissions (an existing file keeps its mode; a new one gets 0o666 minus the
  umask, as ``open`` would give it) and moved into place with ``os.replace``, which is
  atomic on POSIX and Windows.
* :func:`jsonable` — plain JSON types from dataclasses, NumPy values, tuples and paths.
* :func:`physical_memory_bytes`, :func:`memory_limit_bytes` — the budget that bakes and
  renders are checked against before they start.
* :func:`number`, :func:`integer`, :func:`boolean`, :func:`string`, :func:`choice`,
  :func:`vector`, :func:`number_list`, :func:`table`, :func:`tables` — validate one value; a bad one raises ``ValueError`` reading
  ``<field>: <reason>``.  Booleans are never numbers and numbers never booleans
  (``"yes"`` and ``1`` are not ``true``); NaN is always refused; an integer must be
  integral (``3.0`` is accepted as 3, ``2.5`` is not).

This module imports only the standard library: everything (kernels, the Blender side,
bench and tests) may import it.
"""
import contextlib
import dataclasses
import json
import math
import numbers
import os
import re
import secrets
import stat

KERNELS_DIR = os.path.dirname(os.path.abspath(__file__))
ROOT_DIR = os.path.dirname(KERNELS_DIR)
DATA_DIR = os.path.join(KERNELS_DIR, "data")


# --- presets ---------------------------------------------------------------------------------

def preset_root():
    """The ``presets`` folder: beside ``kernels/`` in the repository and in the extension."""
    return os.path.join(ROOT_DIR, "presets")


def preset_dir(kind):
    """``presets/<kind>`` (kind: "atmosphere", "clouds", "quality", "scenes")."""
    return os.path.join(preset_root(), kind)


PRESET_NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")


def preset_name(value, field="preset"):
    """A plain preset name (letters, digits, ``_ . -``, no path, no ``..``, no ``.toml``).

    A preset name never reaches outside its folder: ``/abs/path`` and
    ``../quality/preview`` are refused; a file elsewhere is given with an explicit file
    option (``--atmosphere FILE``, ``--elements FILE``)."""
    string(value, field)
    if not PRESET_NAME_PATTERN.fullmatch(value) or ".." in value or value.lower().endswith(".toml"):
        _fail(field, f"must be a plain preset name (letters, digits, '_', '.', '-'; no path, no "
                     f"'.toml'), got {value!r}")
    return value


def preset_path(kind, name, field="preset"):
    """``presets/<kind>/<name>.toml`` of a plain preset name (:func:`preset_name`)."""
    return os.path.join(preset_dir(kind), f"{preset_name(name, field)}.toml")


def find_preset(kind, name, field="preset"):
    """The path of an existing preset ``name`` of ``kind``; ValueError naming ``field`` and
    listing the presets when the name is not a plain name or not one of them."""
    path = preset_path(kind, name, field)
    if not os.path.isfile(path):
        names = list_preset_names(preset_dir(kind))
        _fail(field, f"unknown {kind} preset {name!r} (have {', '.join(names)})")
    return path


def list_preset_names(folder):
    """Stems of the ``*.toml`` files of ``folder``, sorted ([] when it does not exist)."""
    if not os.path.isdir(folder):
        return []
    return sorted(name[:-5] for name in os.listdir(folder) if name.endswith(".toml"))


# --- atomic files ----------------------------------------------------------------------------

def _umask():
    """The process umask, read without changing it where the OS allows (Linux)."""
    try:
        with open("/proc/self/status", encoding="ascii") as handle:
            for line in handle:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _final_mode(path):
    try:
        return stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        return 0o666 & ~_umask()


def _fsync(path, directory=False):
    if directory and os.name == "nt":
        return  # Windows cannot open a folder for fsync; os.replace is durable there
    try:
        handle = os.open(path, os.O_RDONLY if directory else os.O_RDWR)
    except OSError:
        if directory:
            return
        raise
    try:
        os.fsync(handle)
    except OSError:
        if not directory:
            raise
    finally:
        os.close(handle)


@contextlib.contextmanager
def atomic_target(path, *, suffix=".tmp"):
    """Yield a temporary path beside ``path`` (not yet existing) for the caller to write;
    when the block ends without an exception the file is fsynced, given its final mode and
    moved over ``path``.  On any failure the temporary file is removed and ``path`` is left
    as it was.  ``suffix`` lets writers that pick a format from the name (``.blend``,
    ``.vdb``, ``.npy``) see the right one.
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    temporary = os.path.join(folder, f".{os.path.basename(path)}.{os.getpid()}-{secrets.token_hex(4)}{suffix}")
    try:
        yield temporary
        if not os.path.isfile(temporary):
            raise OSError(f"{path}: the writer produced no file")
        _fsync(temporary)
        os.chmod(temporary, _final_mode(path))
        os.replace(temporary, path)
        _fsync(folder, directory=True)
    finally:
        if os.path.lexists(temporary):
            os.remove(temporary)


def write_bytes_atomic(path, data):
    """Write ``data`` (bytes) to ``path`` atomically; returns ``path``."""
    with atomic_target(path) as temporary:
        with open(temporary, "xb") as stream:
            stream.write(data)
    return os.fspath(path)


def write_text_atomic(path, text, encoding="utf-8"):
    """Write ``text`` to ``path`` atomically; returns ``path``."""
    return write_bytes_atomic(path, text.encode(encoding))


def write_json_atomic(path, data, *, indent=2, sort_keys=False):
    """Write :func:`jsonable` ``(data)`` as JSON (strict: no NaN) to ``path`` atomically."""
    text = json.dumps(jsonable(data), indent=indent, sort_keys=sort_keys, allow_nan=False)
    return write_text_atomic(path, text + "\n")


# --- JSON ------------------------------------------------------------------------------------

def jsonable(value):
    """Plain JSON types from dicts, dataclasses, tuples, NumPy scalars/arrays and paths.

    Non-finite floats become ``None`` (JSON has no NaN); anything else unknown becomes
    its ``repr``.
    """
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return jsonable(dataclasses.asdict(value))
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, set, frozenset)):
        return [jsonable(v) for v in value]
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if hasattr(value, "tolist"):
        return jsonable(value.tolist())
    if hasattr(value, "__fspath__"):
        return os.fspath(value)
    try:
        return jsonable(float(value))
    except (TypeError, ValueError):
        return repr(value)


# --- memory ----------------------------------------------------------------------------------

MEMORY_FRACTION = 0.5
"""Share of the machine's physical memory one bake or render may plan to use."""
FALLBACK_MEMORY_LIMIT_BYTES = 4 << 30
"""The budget where the physical memory cannot be read."""


def physical_memory_bytes():
    """The machine's physical memory in bytes, or None where the OS does not say."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return None


def memory_limit_bytes(fraction=MEMORY_FRACTION):
    """``fraction`` of the physical memory (4 GiB where unknown): the most one bake may use."""
    total = physical_memory_bytes()
    return FALLBACK_MEMORY_LIMIT_BYTES if total is None else int(total * fraction)


# --- validators ------------------------------------------------------------------------------

def _fail(field, reason):
    raise ValueError(f"{field}: {reason}")


def _is_number(value):
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and type(value).__name__ != "bool_"


def _bound(value):
    """An int bound as written (2147483647), a float one compactly (1e+08)."""
    return str(value) if isinstance(value, numbers.Integral) else f"{value:g}"


def _bounds_text(low, high, low_open, high_open):
    if low is not None and high is not None:
        return f"must lie in {'(' if low_open else '['}{_bound(low)}, {_bound(high)}{')' if high_open else ']'}"
    if low is not None:
        return f"must be {'>' if low_open else '>='} {_bound(low)}"
    return f"must be {'<' if high_open else '<='} {_bound(high)}"


def _check_bounds(number, field, low, high, low_open, high_open):
    below = low is not None and (number <= low if low_open else number < low)
    above = high is not None and (number >= high if high_open else number > high)
    if below or above:
        _fail(field, f"{_bounds_text(low, high, low_open, high_open)}, got {number!r}")


def number(value, field, low=None, high=None, *, low_open=False, high_open=False, allow_inf=False):
    """A float within [low, high] (``low_open``/``high_open`` exclude the bound).

    Refuses booleans, strings and None, NaN always, ±inf unless ``allow_inf``.
    """
    if not _is_number(value):
        _fail(field, f"expected a number, got {value!r}")
    result = float(value)
    if math.isnan(result):
        _fail(field, f"must be a number, got NaN")
    if math.isinf(result) and not allow_inf:
        _fail(field, f"must be finite, got {value!r}")
    _check_bounds(result, field, low, high, low_open, high_open)
    return result


def integer(value, field, low=None, high=None):
    """An int within [low, high]; an integral float (3.0) counts, 2.5 or True does not."""
    if not _is_number(value):
        _fail(field, f"expected a whole number, got {value!r}")
    if isinstance(value, numbers.Integral):
        result = int(value)
    else:
        as_float = float(value)
        if not (math.isfinite(as_float) and as_float.is_integer()):
            _fail(field, f"expected a whole number, got {value!r}")
        result = int(as_float)
    _check_bounds(result, field, low, high, False, False)
    return result


def boolean(value, field):
    """A real boolean (``true``/``false``); 1, "yes" and None are refused."""
    if isinstance(value, bool) or type(value).__name__ == "bool_":
        return bool(value)
    _fail(field, f"expected true or false, got {value!r}")


def string(value, field, *, allow_empty=False):
    """A str (non-empty unless ``allow_empty``)."""
    if not isinstance(value, str):
        _fail(field, f"expected a string, got {value!r}")
    if not value and not allow_empty:
        _fail(field, "must not be empty")
    return value


def choice(value, field, choices):
    """``value`` if it is one of ``choices``."""
    choices = tuple(choices)
    if isinstance(value, bool) or value not in choices:
        _fail(field, f"must be one of {', '.join(str(c) for c in choices)}, got {value!r}")
    return value


def vector(value, field, length, *, bound=None):
    """A tuple of ``length`` finite floats (each within ±``bound`` when given)."""
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != length:
        _fail(field, f"expected {length} numbers, got {value!r}")
    items = list(value)
    if not all(_is_number(v) for v in items):
        _fail(field, f"expected {length} numbers, got {value!r}")
    result = tuple(float(v) for v in items)
    if not all(math.isfinite(v) for v in result):
        _fail(field, f"must be finite, got {value!r}")
    if bound is not None and any(abs(v) > bound for v in result):
        _fail(field, f"must be within ±{bound:g}, got {value!r}")
    return result


def table(value, field, *, allowed=None, required=()):
    """A TOML table (dict) with only ``allowed`` keys (when given) and every ``required`` one.

    ``medium = "fog"`` or ``noise = [1]`` is refused as "<field>: expected a table"."""
    if not isinstance(value, dict):
        _fail(field, f"expected a table, got {value!r}")
    if allowed is not None:
        unknown = sorted(str(k) for k in set(value) - set(allowed))
        if unknown:
            _fail(field, f"unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}")
    for key in required:
        if key not in value:
            _fail(field, f"missing key '{key}'")
    return value


def tables(value, field, *, min_length=1):
    """A list of tables (TOML ``[[array of tables]]``); ``elements = [1, 2]`` is refused."""
    if not isinstance(value, (list, tuple)) or len(value) < min_length:
        _fail(field, f"expected a list of at least {min_length} table(s), got {value!r}")
    for index, item in enumerate(value):
        table(item, f"{field}[{index}]")
    return list(value)


def number_list(value, field, low=None, high=None, *, min_length=1, increasing=False):
    """A tuple of finite floats within [low, high]; ``increasing`` requires strict order
    (an unsorted spectral table is refused, not silently interpolated)."""
    if isinstance(value, (str, bytes, dict)) or not hasattr(value, "__len__") or len(value) < min_length:
        _fail(field, f"expected a list of at least {min_length} number(s), got {value!r}")
    result = tuple(number(v, f"{field}[{i}]", low, high) for i, v in enumerate(value))
    if increasing:
        for i in range(1, len(result)):
            if not result[i] > result[i - 1]:
                _fail(field, f"must increase strictly, but [{i - 1}] = {result[i - 1]!r} and "
                             f"[{i}] = {result[i]!r}")
    return result
