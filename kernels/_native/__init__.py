"""Access to the optional C extension modules that run the kernels' hot loops.

``load("sky")`` returns the compiled module ``_sky`` or ``None``.  It looks first for an
in-place development build (``kernels/_native/_sky*.so``, from ``make setup``), then for
the ``skyaddon_native`` wheel that the linux-x64 extension zip bundles.  When neither
exists (other platforms, or a build without a compiler) the callers fall back to their
NumPy reference paths; a one-line notice says so, once per module.

Set ``SKYADDON_NATIVE=0`` in the environment to force the NumPy paths.
"""
import importlib
import os
import sys

_cache = {}


def native_enabled():
    """False when the user disabled the C paths with SKYADDON_NATIVE=0."""
    return os.environ.get("SKYADDON_NATIVE", "1") not in ("0", "false", "no", "off")


def load(name):
    """The compiled module ``_<name>``, or None (with a one-line notice) when absent."""
    if not native_enabled():
        return None
    if name in _cache:
        return _cache[name]
    module = None
    for qualified in (f"{__name__}._{name}", f"skyaddon_native._{name}"):
        try:
            module = importlib.import_module(qualified)
            break
        except ImportError:
            continue
    if module is None:
        print(
            f"skyaddon: C extension '_{name}' not available on this platform; "
            "using the NumPy path (same results, slower)",
            file=sys.stderr,
        )
    _cache[name] = module
    return module


def require(name):
    """The compiled module ``_<name>``; raises ImportError with the fix when absent."""
    module = load(name)
    if module is None:
        raise ImportError(
            f"the C extension '_{name}' is not built: run `make setup` "
            "(or unset SKYADDON_NATIVE=0)"
        )
    return module
