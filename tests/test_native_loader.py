"""The C-extension loader: in-place builds first, then the bundled wheel, else NumPy with a
one-line notice printed once (what users on platforms without the wheel see)."""
import pathlib

from kernels import _native

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent


def test_every_c_source_is_built_and_loads_in_place():
    names = sorted(p.stem for p in (REPO_ROOT / "kernels" / "_native" / "src").glob("*.c"))
    assert names, "no C sources"
    for name in names:
        module = _native.load(name)
        assert module is not None and module.__name__ == f"kernels._native._{name}"


def test_a_missing_module_falls_back_with_one_line_notice_once(capsys, monkeypatch):
    monkeypatch.setattr(_native, "_cache", {})
    assert _native.load("no_such_kernel") is None
    assert _native.load("no_such_kernel") is None
    notice = capsys.readouterr().err
    assert notice.count("\n") == 1 and "_no_such_kernel" in notice and "NumPy" in notice


def test_disabled_by_environment(monkeypatch):
    monkeypatch.setenv("SKYADDON_NATIVE", "0")
    assert _native.load("sky") is None
