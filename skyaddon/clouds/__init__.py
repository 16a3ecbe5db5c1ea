"""Clouds in Blender: metaball proxies the artist edits (:mod:`.proxies`), baked to OpenVDB
density and shown as Volume objects (:mod:`.bake`) with a physical cloud material
(:mod:`.materials`), Cycles' step cap their sizes need (:mod:`.steps`), and cloud fields,
populations of clouds over a region (:mod:`.fields`).

May import ``bpy``, ``mathutils``, the kernels and the add-on's ``properties``, ``ranges``,
``convert``, ``paths``, ``scene_fit`` and ``sky`` (the sun and sky that light the emissive
preview); nothing here imports the pipeline, panels or operators.
"""
from .bake import (bake_and_apply_clouds, cloud_status, description_hash, effective_voxel_size_m,
                   remove_orphan_volumes)
from .fields import (add_cloud_field, bake_and_apply_fields, cloud_fields, field_reports, field_spec, field_status,
                     make_editable)
from .materials import EMISSIVE_SCALE, FIELD_VOLUME_ROLE, apply_cloud_render_settings
from .steps import apply_volume_max_steps
from .proxies import add_cloud, add_cloud_from_description, cloud_description, cloud_proxies, element_to_world, \
    world_elements

__all__ = ["EMISSIVE_SCALE", "FIELD_VOLUME_ROLE", "add_cloud", "add_cloud_field", "add_cloud_from_description",
           "apply_cloud_render_settings", "apply_volume_max_steps", "bake_and_apply_clouds", "bake_and_apply_fields",
           "cloud_description",
           "cloud_fields", "cloud_proxies", "cloud_status", "description_hash", "element_to_world",
           "effective_voxel_size_m", "field_reports", "field_spec", "field_status", "make_editable",
           "remove_orphan_volumes",
           "world_elements"]
