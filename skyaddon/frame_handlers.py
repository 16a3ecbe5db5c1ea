"""Frame-change handlers: one way to register a per-frame update and to report its failure.

A handler cannot report to the status bar, so a failure of the expected kinds (bad input, a
file, memory) is printed once per frame as ``skyaddon: <what> for frame N: <reason>`` and the
frame renders with what the scene already holds.  Imports only ``bpy``.
"""
import functools

import bpy

EXPECTED_FAILURES = (ValueError, OSError, MemoryError, RuntimeError, KeyError)


def frame_handler(what, wanted):
    """Decorate ``update(scene)`` into a persistent ``frame_change_pre`` handler that runs it
    when ``wanted(scene)`` and prints an expected failure, naming ``what`` and the frame."""
    def decorate(update):
        @bpy.app.handlers.persistent
        @functools.wraps(update)
        def on_frame_change(scene, _depsgraph=None):
            if not wanted(scene):
                return
            try:
                update(scene)
            except EXPECTED_FAILURES as exc:
                print(f"skyaddon: {what} for frame {scene.frame_current}: {' '.join(str(exc).split())}")
        return on_frame_change
    return decorate


def register(handler, on_unregister=None):
    """Append ``handler`` to ``frame_change_pre`` once; return the action that removes it (every
    copy) and then calls ``on_unregister`` (a cache to clear)."""
    if handler not in bpy.app.handlers.frame_change_pre:
        bpy.app.handlers.frame_change_pre.append(handler)

    def unregister():
        while handler in bpy.app.handlers.frame_change_pre:
            bpy.app.handlers.frame_change_pre.remove(handler)
        if on_unregister is not None:
            on_unregister()
    return unregister
