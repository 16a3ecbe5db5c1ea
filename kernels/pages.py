"""Memory pages of NumPy's arrays: :func:`small_pages`.

Imports only the standard library (NumPy when :func:`small_pages` is entered).
"""
import contextlib
import importlib
import threading

_PAGES_LOCK = threading.Lock()
_pages_state = {"depth": 0, "previous": None}


def _madvise_hugepage_setter():
    """NumPy's switch of its transparent-huge-page advice (None where it has none)."""
    for name in ("numpy._core.multiarray", "numpy.core.multiarray"):
        try:
            module = importlib.import_module(name)
        except ImportError:
            continue
        setter = getattr(module, "_set_madvise_hugepage", None)
        if setter is not None:
            return setter
    return None


@contextlib.contextmanager
def small_pages():
    """Inside, NumPy does not advise the kernel to back new arrays with transparent huge pages.

    On Linux NumPy asks for huge pages for every array of 4 MiB or more; the kernel then
    zeroes (and may first compact) 2 MiB per first touch.  For a kernel that makes many
    short-lived arrays of tens of MB that is most of its time on the 2-core machine of
    docs/BENCHMARKS.md (the accurate multiple-scattering tables: 11.7 of 17 CPU s, against
    2.3 s with ordinary pages).  Process-wide while any caller is inside (nested and
    concurrent uses are counted); the previous setting comes back when the last one leaves.
    """
    setter = _madvise_hugepage_setter()
    if setter is None:
        yield
        return
    with _PAGES_LOCK:
        if _pages_state["depth"] == 0:
            _pages_state["previous"] = setter(False)
        _pages_state["depth"] += 1
    try:
        yield
    finally:
        with _PAGES_LOCK:
            _pages_state["depth"] -= 1
            if _pages_state["depth"] == 0:
                setter(bool(_pages_state["previous"]))
