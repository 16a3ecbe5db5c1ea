"""Every operator: undoable, runs in background mode (also with a context override),
forwards the kernels' progress to the window manager and reports failures."""
import contextlib

import bpy
import pytest

pytestmark = pytest.mark.blender

from addon_helpers import addon_module, enable_addon, reset_scene  # noqa: E402

OPERATORS = ("bake_sky", "add_cloud", "bake_clouds", "setup_render")


@pytest.fixture(scope="module", autouse=True)
def addon():
    return enable_addon()


@pytest.mark.parametrize("name", OPERATORS)
def test_operator_is_registered_undoable_and_documented(name):
    cls = getattr(bpy.types, f"SKYADDON_OT_{name}")
    assert cls.bl_idname == f"skyaddon.{name}"
    assert {"REGISTER", "UNDO"} <= set(cls.bl_options)
    assert cls.__doc__ and cls.bl_label
    assert getattr(bpy.ops.skyaddon, name).poll()


def test_operators_act_on_the_overridden_scene():
    reset_scene()
    main = bpy.context.scene
    other = bpy.data.scenes.new("Other")
    other.skyaddon.cloud_voxel_size_m = 40.0
    other.skyaddon.cloud_size_m = 300.0
    with bpy.context.temp_override(scene=other):
        assert bpy.ops.skyaddon.setup_render(quality="final") == {"FINISHED"}
        assert bpy.ops.skyaddon.add_cloud(preset="cumulus-humilis") == {"FINISHED"}
        assert bpy.ops.skyaddon.bake_clouds() == {"FINISHED"}
    assert other.render.engine == "CYCLES" and other.render.resolution_x == 1920
    assert main.render.engine != "CYCLES"
    assert any(o.type == "VOLUME" for o in other.objects)
    assert not any(o.type in ("VOLUME", "META") for o in main.objects)


def test_long_operators_report_progress(monkeypatch):
    """Bake Clouds drives window_manager.progress_* from the kernel's callback."""
    scene = reset_scene()
    scene.skyaddon.cloud_voxel_size_m = 25.0
    scene.skyaddon.cloud_size_m = 400.0
    assert bpy.ops.skyaddon.add_cloud(preset="cumulus-humilis", seed=5) == {"FINISHED"}
    module = addon_module("operators.bake_clouds")
    common = addon_module("operators._common")
    seen = []

    @contextlib.contextmanager
    def recording(context):
        with common.progress_bar(context) as progress:
            def record(fraction, message=""):
                seen.append(fraction)
                progress(fraction, message)
            yield record

    monkeypatch.setattr(module, "progress_bar", recording)
    assert bpy.ops.skyaddon.bake_clouds() == {"FINISHED"}
    assert seen and seen[-1] == pytest.approx(1.0)
    assert all(0.0 <= f <= 1.0 for f in seen)
    assert seen == sorted(seen)


def test_failures_are_reported_not_raised_inside_blender(monkeypatch):
    """A kernel exception becomes one ERROR report (bpy.ops raises it as RuntimeError
    in scripts) and the operator is cancelled."""
    scene = reset_scene()
    scene.skyaddon.cloud_voxel_size_m = 25.0
    bpy.ops.skyaddon.add_cloud(preset="cumulus-humilis")
    clouds = addon_module("kernels.clouds")

    def broken(*_args, **_kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(clouds, "bake_cloud", broken)
    with pytest.raises(RuntimeError, match="Bake Clouds failed: disk full"):
        bpy.ops.skyaddon.bake_clouds()
    assert not [o for o in scene.objects if o.type == "VOLUME"]
