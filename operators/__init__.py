"""bpy operators of skyaddon: thin wrappers that gather inputs, call kernels/ and update Blender data."""
