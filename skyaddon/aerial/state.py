"""The scene's aerial-perspective state: the table images the add-on owns and the lookup
layout, recorded on the scene so that every cloud material rebuilt later (Bake Clouds,
Setup Render, the emissive switch) gets the same haze (:func:`cloud_haze`).

Each cloud gets its own slice of the table along its azimuth (an image named on the cloud's
Volume object, ``SLICE_KEY``); a cloud field's clouds share the slice of their 5° sector
(``ranges.FIELD_SECTOR_DEG``), and a cloud without a slice reads the whole table.  Images
and the compositor group are the add-on's data-blocks, recognised by their role
(``properties.ROLE_KEY``), never by name.
"""
import json

import bpy
import numpy as np

from .. import properties

STATE_KEY = "skyaddon_aerial"
ATLAS_ROLE = "aerial_table"
PHASE_ROLE = "aerial_phases"
GROUP_ROLE = "aerial_compositor"
SLICE_ROLE = "aerial_cloud_slice"
SLICE_KEY = "skyaddon_aerial_slice"      # on a cloud volume object: the name of its slice image


def owned_image(role, name, pixels, owner=None):
    """The add-on's float, non-colour image of ``role`` holding ``pixels`` (H, W, 4, row 0 at
    the bottom), created or resized as needed and packed into the file."""
    height, width = pixels.shape[:2]
    image = next((i for i in bpy.data.images if i.get(properties.ROLE_KEY) == role
                  and (owner is None or i.get("skyaddon_owner") == owner)), None)
    if image is not None and tuple(image.size) != (width, height):
        bpy.data.images.remove(image)
        image = None
    if image is None:
        image = bpy.data.images.new(name, width, height, alpha=True, float_buffer=True, is_data=True)
        image[properties.ROLE_KEY] = role
        if owner is not None:
            image["skyaddon_owner"] = owner
    image.colorspace_settings.name = "Non-Color"
    image.pixels.foreach_set(np.ascontiguousarray(pixels, dtype=np.float32).ravel())
    image.update()
    image.pack()
    return image


def store(scene, layout, camera_m, slice_layout):
    """Record that ``scene`` has aerial perspective with these lookup layouts and camera."""
    scene[STATE_KEY] = json.dumps({"layout": layout, "slice_layout": slice_layout,
                                   "camera_m": [float(c) for c in camera_m]})


def clear(scene):
    """Forget the scene's aerial perspective and remove the add-on's table images and
    compositor group once nothing uses them (a user's data-blocks are never touched)."""
    if STATE_KEY in scene:
        del scene[STATE_KEY]
    for obj in scene.objects:
        if SLICE_KEY in obj:
            del obj[SLICE_KEY]
    group = properties.find_role(bpy.data.node_groups, GROUP_ROLE)
    if group is not None and group.users == 0:
        bpy.data.node_groups.remove(group)
    for image in [i for i in bpy.data.images if i.get(properties.ROLE_KEY) in (ATLAS_ROLE, PHASE_ROLE, SLICE_ROLE)]:
        if image.users == 0:
            bpy.data.images.remove(image)


def cloud_haze(scene, volume_object=None):
    """What the material of the cloud ``volume_object`` needs to be seen through the air, or
    None when the scene has no aerial perspective (or its images are gone).

    A cloud with its own slice (``SLICE_KEY``, set when aerial perspective is set up) gets
    {layout, camera_m, slice, phases}: the table along its azimuth (a cloud field's clouds:
    along their 5° sector, one material per medium and sector).  Any other — a cloud baked
    after the last set-up, or ``volume_object`` None — gets {layout, camera_m, atlas, phases}:
    the whole camera table, as the compositor reads it."""
    text = scene.get(STATE_KEY) if scene is not None else None
    if not text:
        return None
    phases = properties.find_role(bpy.data.images, PHASE_ROLE)
    if phases is None:
        return None
    try:
        data = json.loads(text)
        camera = tuple(data["camera_m"])
        name = volume_object.get(SLICE_KEY) if volume_object is not None else None
        image = bpy.data.images.get(name) if name else None
        if image is not None and image.get(properties.ROLE_KEY) == SLICE_ROLE and data.get("slice_layout"):
            return {"layout": data["slice_layout"], "camera_m": camera, "slice": image, "phases": phases}
        atlas = properties.find_role(bpy.data.images, ATLAS_ROLE)
        if atlas is None:
            return None
        return {"layout": data["layout"], "camera_m": camera, "atlas": atlas, "phases": phases}
    except (ValueError, KeyError, TypeError):
        return None
