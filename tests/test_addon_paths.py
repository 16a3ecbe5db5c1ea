"""The add-on's data goes to the extension's user cache, never into the add-on folder."""
import os

import pytest

pytestmark = pytest.mark.blender

from addon_helpers import REPO_ROOT, addon_module, enable_addon  # noqa: E402


@pytest.fixture(scope="module")
def paths():
    enable_addon()
    return addon_module("skyaddon.paths")


def test_cache_dir_is_inside_the_extension_user_folder(paths):
    import bpy
    path = paths.cache_dir("sky")
    user_root = bpy.utils.extension_path_user(paths.ROOT_PACKAGE)
    assert os.path.isdir(path)
    assert os.path.commonpath([path, user_root]) == user_root
    assert path.replace(os.sep, "/").endswith("cache/sky")
    assert paths.is_extension_cache(path)
    # Never the add-on folder (Blender wipes it on upgrade).
    assert os.path.commonpath([os.path.realpath(path), str(REPO_ROOT)]) != str(REPO_ROOT)


def test_cache_dirs_are_separate_per_kind(paths):
    assert paths.cache_dir("sky") != paths.cache_dir("clouds")


def test_fallback_without_extension_uses_env_then_platform(paths, monkeypatch, tmp_path):
    # When not loaded as an extension, extension_path_user raises ValueError.
    monkeypatch.setattr(paths, "ROOT_PACKAGE", "not_an_extension")
    monkeypatch.setenv("SKYADDON_CACHE_DIR", str(tmp_path / "env"))
    assert paths.cache_dir("sky") == str(tmp_path / "env" / "sky")
    assert os.path.isdir(tmp_path / "env" / "sky")
    monkeypatch.delenv("SKYADDON_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.setattr(paths.sys, "platform", "linux")
    assert paths.cache_dir("clouds") == str(tmp_path / "xdg" / "skyaddon" / "clouds")


@pytest.mark.parametrize("bad", ["", "../escape", "/abs", "a//b", "./x", None])
def test_bad_subdir_is_refused_naming_the_field(paths, bad):
    with pytest.raises(ValueError, match="subdir"):
        paths.cache_dir(bad)
