"""Registers every class of the add-on, in dependency order, and undoes it exactly.

Order: property groups (the operators and panels read them), the scene/object pointer
properties, operators, panels, the headless CLI command, then the frame-change handlers
(the sky of each frame, ``sky.animation``, then its air, ``aerial.scene``).  ``unregister`` undoes
exactly what was done, backwards, so a half-failed register still unregisters cleanly
and enabling/disabling twice in a row leaves nothing behind.
"""
import bpy

from . import cli, panels, properties, sky
from .aerial import scene as aerial_scene
from ..operators import CLASSES as OPERATOR_CLASSES

_done = []   # undo actions, in the order they were done


def _register_class(cls):
    bpy.utils.register_class(cls)
    _done.append(lambda: bpy.utils.unregister_class(cls))


def register():
    if _done:
        return
    try:
        for cls in properties.CLASSES:
            _register_class(cls)
        properties.register_properties()
        _done.append(properties.unregister_properties)
        for cls in (*OPERATOR_CLASSES, *panels.CLASSES):
            _register_class(cls)
        cli.register_cli()
        _done.append(cli.unregister_cli)
        _done.append(sky.register_handler())
        _done.append(aerial_scene.register_handler())
    except Exception:
        unregister()
        raise


def unregister():
    while _done:
        _done.pop()()


def registered_classes():
    """Every bpy class the add-on registers (for tests and docs)."""
    return (*properties.CLASSES, *OPERATOR_CLASSES, *panels.CLASSES)
