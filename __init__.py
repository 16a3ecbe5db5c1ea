"""skyaddon: physically based skies and metaball clouds for Cycles (Blender extension entry).

Blender imports this folder as ``bl_ext.<repository>.skyaddon``; everything below uses
relative imports.  This file only registers and unregisters.
"""


def register():
    from .skyaddon import registration
    registration.register()


def unregister():
    from .skyaddon import registration
    registration.unregister()
