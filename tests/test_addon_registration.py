"""The add-on registers and unregisters cleanly, twice, and leaves nothing behind."""
import bpy
import pytest

pytestmark = pytest.mark.blender

from addon_helpers import PACKAGE, addon_module, disable_addon, enable_addon, is_enabled  # noqa: E402

OPERATORS = ("bake_sky", "add_cloud", "bake_clouds", "setup_render")


def _registered_state():
    ops = {name: hasattr(bpy.types, f"SKYADDON_OT_{name}") for name in OPERATORS}
    return {
        "scene_props": hasattr(bpy.types.Scene, "skyaddon"),
        "object_props": hasattr(bpy.types.Object, "skyaddon_cloud"),
        "operators": ops,
        "panels": sorted(n for n in dir(bpy.types) if "_PT_skyaddon_" in n),
    }


def test_register_unregister_twice():
    for _round in range(2):
        enable_addon()
        assert is_enabled()
        state = _registered_state()
        assert state["scene_props"] and state["object_props"]
        assert all(state["operators"].values()), state["operators"]
        # Four sections, each in the viewport sidebar and in World properties.
        assert len(state["panels"]) == 8, state["panels"]
        # The operators are callable through bpy.ops (poll passes on a scene).
        assert bpy.ops.skyaddon.setup_render.poll()
        # Scene settings exist on every scene with their documented defaults.
        settings = bpy.context.scene.skyaddon
        assert settings.sky_model == "PHYSICAL"
        assert settings.quality == "preview"
        disable_addon()
        assert not is_enabled()
        state = _registered_state()
        assert not state["scene_props"] and not state["object_props"]
        assert not any(state["operators"].values())
        assert state["panels"] == []
    enable_addon()   # later tests in the same process expect it enabled


def test_registration_lists_every_class_once():
    enable_addon()
    registration = addon_module("skyaddon.registration")
    classes = registration.registered_classes()
    assert len(set(classes)) == len(classes)
    for cls in classes:
        assert cls.is_registered, cls


def test_register_cli_command_is_registered_and_removed():
    enable_addon()
    cli = addon_module("skyaddon.cli")
    assert cli._cli_handle is not None
    disable_addon()
    assert cli._cli_handle is None
    enable_addon()


def test_settings_are_saved_in_the_blend(tmp_path):
    enable_addon()
    from addon_helpers import reset_scene
    scene = reset_scene()
    scene.skyaddon.sun_elevation_deg = 12.5
    scene.skyaddon.atmosphere_preset = "custom-name"
    scene.skyaddon.quality = "final"
    path = str(tmp_path / "saved.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    reset_scene()
    assert bpy.context.scene.skyaddon.sun_elevation_deg != 12.5
    bpy.ops.wm.open_mainfile(filepath=path)
    settings = bpy.context.scene.skyaddon
    assert settings.sun_elevation_deg == pytest.approx(12.5)
    assert settings.atmosphere_preset == "custom-name"
    assert settings.quality == "final"
    reset_scene()
    assert PACKAGE in bpy.context.preferences.addons
