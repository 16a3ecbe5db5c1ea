"""Registers every class of the add-on, in dependency order, and undoes it exactly."""
import bpy

_CLASSES = []


def register():
    for cls in _CLASSES:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)
