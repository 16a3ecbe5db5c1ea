"""The sky in Blender: what a bake depends on (:mod:`.inputs`), the bake and its cache
(:mod:`.bake`), the world that shows it (:mod:`.world`), the sun lamp (:mod:`.sun`), a
time-lapse's skies (:mod:`.time_lapse`) and the frame-change handler (:mod:`.animation`).

May import ``bpy``, the kernels and the add-on's ``properties``, ``quality``, ``ranges``,
``convert``, ``paths``, ``scene_fit`` and ``sun_place``; nothing here imports the clouds, the
pipeline, panels or operators.
"""
from .animation import frame_sky, is_time_lapse, register_handler, time_lapse_sky
from .bake import bake_and_apply_sky, bake_sky_file, baked_sky_record, sky_status
from .inputs import (KernelCall, bake_arguments, inputs_hash, kernel_call, multiple_scattering_choice,
                     multiple_scattering_expected_error, sky_inputs, sky_quality_settings, sun_direction_for,
                     texture_size)
from .sun import find_sky_sun
from .world import find_sky_world

__all__ = ["KernelCall", "bake_and_apply_sky", "bake_arguments", "bake_sky_file", "baked_sky_record", "find_sky_sun",
           "find_sky_world", "frame_sky", "inputs_hash", "is_time_lapse", "kernel_call", "multiple_scattering_choice",
           "multiple_scattering_expected_error", "register_handler", "sky_inputs", "sky_quality_settings", "sky_status",
           "time_lapse_sky",
           "sun_direction_for", "texture_size"]
