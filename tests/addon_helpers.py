"""Load the repository as a real Blender extension inside the test process.

Blender imports an extension folder ``<repo dir>/skyaddon`` as the package
``bl_ext.<repo module>.skyaddon``; only then do the add-on's relative imports
(``from ..kernels import sky``) and ``bpy.utils.extension_path_user`` work.  Tests do the
same: a temporary extension repository (``source="USER"``, custom directory) holds a
symlink ``skyaddon`` -> the repository root, and ``addon_utils.enable`` imports it.

``conftest.py`` points ``BLENDER_USER_RESOURCES`` at a throw-away folder before ``bpy`` is
imported, so the repository entry and the extension's user cache never touch the real
user configuration.

Use::

    from addon_helpers import enable_addon, disable_addon, reset_scene
    root = enable_addon()          # module bl_ext.skyaddon_test.skyaddon
    root.skyaddon.sky.bake_and_apply_sky(bpy.context.scene)
"""
import importlib
import os
import pathlib
import sys
import tempfile

import bpy
import addon_utils

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
REPO_MODULE = "skyaddon_test"
EXTENSION_ID = "skyaddon"
PACKAGE = f"bl_ext.{REPO_MODULE}.{EXTENSION_ID}"

_state = {"repo_dir": None}


def _repository():
    """The temporary extension repository (created once per process)."""
    repos = bpy.context.preferences.extensions.repos
    for repo in repos:
        if repo.module == REPO_MODULE:
            return repo
    if _state["repo_dir"] is None:
        repo_dir = tempfile.mkdtemp(prefix="skyaddon-test-extrepo-")
        os.symlink(REPO_ROOT, os.path.join(repo_dir, EXTENSION_ID), target_is_directory=True)
        _state["repo_dir"] = repo_dir
    return repos.new(name=REPO_MODULE, module=REPO_MODULE,
                     custom_directory=_state["repo_dir"], source="USER")


def enable_addon():
    """Enable the add-on as an extension and return its root package module."""
    _repository()
    errors = []
    module = addon_utils.enable(PACKAGE, default_set=True, handle_error=errors.append)
    if errors:
        raise errors[0]
    if module is None:
        raise RuntimeError(f"addon_utils.enable({PACKAGE!r}) returned None")
    return module


def disable_addon():
    """Disable the add-on (its unregister() runs); the repository entry stays."""
    errors = []
    addon_utils.disable(PACKAGE, default_set=True, handle_error=errors.append)
    if errors:
        raise errors[0]


def is_enabled():
    module = sys.modules.get(PACKAGE)
    return bool(module is not None and getattr(module, "__addon_enabled__", False))


def addon_module(name):
    """A submodule of the loaded add-on, e.g. ``addon_module("skyaddon.sky")``."""
    return importlib.import_module(f"{PACKAGE}.{name}")


def reset_scene():
    """An empty file (no objects, worlds or lights); the add-on stays enabled."""
    bpy.ops.wm.read_homefile(use_empty=True)
    return bpy.context.scene


def render_pixels(scene, folder):
    """Render ``scene`` with Cycles and return its scene-linear RGB as float32 (H, W, 3)."""
    bpy.ops.render.render(write_still=False, scene=scene.name)
    return read_render_result(scene, os.path.join(str(folder), "render.exr"))


def read_render_result(scene, path):
    """The Render Result as float32 (H, W, 3) scene-linear RGB.

    Saved to ``path`` as an uncompressed 32-bit EXR (Blender cannot hand its pixels to
    Python in background mode), read back with the OpenImageIO module that ships with
    ``bpy``, then removed.  Also used by bench/tradeoffs_cycles.py.
    """
    import numpy as np
    settings = scene.render.image_settings
    settings.media_type = "IMAGE"
    settings.file_format = "OPEN_EXR"
    settings.color_mode = "RGB"
    settings.color_depth = "32"
    settings.exr_codec = "NONE"
    bpy.data.images["Render Result"].save_render(path, scene=scene)
    bpy.utils.expose_bundled_modules()
    import OpenImageIO as oiio
    image = oiio.ImageInput.open(path)
    try:
        pixels = np.asarray(image.read_image("float"), dtype=np.float32)
    finally:
        image.close()
    os.remove(path)
    return pixels[..., :3]


def cloud_pixels(scene, volumes, with_clouds, folder):
    """(the clear render, its luminance weights, the cloud mask) for a render ``with_clouds``.

    Renders ``scene`` again with ``volumes`` hidden; a pixel is the clouds' when they change
    its luminance by more than 10 % of the clear sky's (their boxes alone would include open
    sky).  The volumes stay hidden.
    """
    for obj in volumes:
        obj.hide_render = True
    bpy.ops.render.render(write_still=False, scene=scene.name)
    clear = read_render_result(scene, os.path.join(str(folder), "clear.exr"))
    weights = addon_module("kernels.colour_space").luminance_weights()
    mask = abs((with_clouds - clear) @ weights) > 0.1 * (clear @ weights)
    return clear, weights, mask


def read_image_file(path):
    """An image file (EXR, PNG) as float32 (H, W, C), read with the OpenImageIO that ships with bpy."""
    import numpy as np
    bpy.utils.expose_bundled_modules()
    import OpenImageIO as oiio
    image = oiio.ImageInput.open(str(path))
    assert image is not None, f"cannot open {path}"
    try:
        return np.asarray(image.read_image("float"), dtype=np.float32)
    finally:
        image.close()


def render_image(scene, path):
    """Render ``scene`` to the file ``path`` (in the scene's file format) and return its pixels
    as float32 (H, W, C), rows top-down."""
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True, scene=scene.name)
    return read_image_file(path)
