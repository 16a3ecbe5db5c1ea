"""Test configuration shared by the whole suite.

The suite runs kernel tests (plain NumPy) and Blender tests (marked ``blender``) in one
command.  Nothing is skipped for a missing dependency: a missing ``bpy``, ``openvdb`` or
C extension is an error, because a green run must mean everything was tested.

Blender writes preferences and installed extensions under its user resource folder;
``BLENDER_USER_RESOURCES`` points it at a throw-away folder before ``bpy`` is imported
anywhere, so tests never touch a real ``~/.config/blender``.
"""
import os
import pathlib
import tempfile

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
_USER_RESOURCES = tempfile.mkdtemp(prefix="skyaddon-test-blender-user-")
os.environ["BLENDER_USER_RESOURCES"] = _USER_RESOURCES
os.environ.setdefault("SKYADDON_CACHE_DIR", os.path.join(_USER_RESOURCES, "cache"))

import pytest  # noqa: E402


def pytest_sessionstart(session):
    """Fail the whole run at once if a required piece of the environment is missing."""
    missing = []
    try:
        import bpy  # noqa: F401
    except ImportError as exc:
        missing.append(f"bpy ({exc}); run `make setup`")
    try:
        from kernels.openvdb_module import get_openvdb
        get_openvdb()
    except ImportError as exc:
        missing.append(f"openvdb ({exc})")
    if os.environ.get("SKYADDON_NATIVE", "1") != "0":
        from kernels import _native
        for name in _native_module_names():
            if _native.load(name) is None:
                missing.append(f"C extension _{name}; run `make setup`")
    if missing:
        raise pytest.UsageError("test environment incomplete: " + "; ".join(missing))


def _native_module_names():
    src = REPO_ROOT / "kernels" / "_native" / "src"
    return sorted(p.stem for p in src.glob("*.c"))


@pytest.fixture(scope="module")
def single_scattering():
    """Kernel calls without ``multiple_scattering`` get single scattering only ("off").

    For the tests of the single-scattering march, its quadrature and its table, whose
    closed forms and references are single scattering; multiple scattering has its own
    tests (tests/test_sky_ms_*.py).  Module-scoped, so hypothesis tests may use it.
    """
    from kernels.sky import multiple_scattering

    patch = pytest.MonkeyPatch()
    patch.setattr(multiple_scattering, "DEFAULT_METHOD", "off")
    yield
    patch.undo()


@pytest.fixture(scope="session")
def repo_root():
    return REPO_ROOT
