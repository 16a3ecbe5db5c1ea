"""Cycles settings from a quality level (``presets/quality/*.toml``).

Only render settings change here; the scene's objects, worlds and materials stay as they
are, except that the emissive fast preview switches the add-on's own cloud materials.
Run it after Bake Sky: the clamps follow the film exposure the sky bake sets.
The volume integrator (biased ray marching or null scattering) is the preset's, chosen
from docs/TRADEOFFS_CYCLES.md.  Volume bounces are 0 when the scene has no clouds: a bounce budget for volumes costs
time on every path even when no volume is hit (Cycles' default is 0 as well).
"""
import bpy

from . import properties
from . import quality as quality_presets


def scene_has_clouds(scene):
    """True when a Volume object of the scene is visible in renders."""
    return any(obj.type == "VOLUME" and not obj.hide_render for obj in scene.objects)


def apply_quality(scene, quality_name, *, emissive_preview=False, has_clouds=None):
    """Configure Cycles on ``scene`` for the quality level; returns what was set.

    ``emissive_preview`` switches the add-on's cloud materials to the seed project's
    self-lit approximation (see :mod:`.cloud_objects`) and renders them with a single
    volume bounce; otherwise the physical materials and the preset's bounces are used.
    """
    if not isinstance(scene, bpy.types.Scene):
        raise TypeError(f"scene: expected a bpy Scene, got {scene!r}")
    preset = quality_presets.load_quality(quality_name)
    if has_clouds is None:
        has_clouds = scene_has_clouds(scene)

    render = scene.render
    render.engine = "CYCLES"
    render.resolution_x = preset.resolution_x
    render.resolution_y = preset.resolution_y
    render.resolution_percentage = 100

    cycles = scene.cycles
    cycles.samples = preset.samples
    cycles.use_adaptive_sampling = preset.adaptive_threshold > 0.0
    if cycles.use_adaptive_sampling:
        cycles.adaptive_threshold = preset.adaptive_threshold
        cycles.adaptive_min_samples = preset.adaptive_min_samples
    cycles.time_limit = preset.time_limit_s
    cycles.use_denoising = preset.denoise
    if preset.denoise:
        cycles.denoiser = "OPENIMAGEDENOISE"
    cycles.max_bounces = preset.max_bounces
    cycles.diffuse_bounces = preset.diffuse_bounces
    cycles.glossy_bounces = preset.glossy_bounces
    cycles.transmission_bounces = preset.transmission_bounces
    cycles.transparent_max_bounces = preset.transparent_bounces
    if not has_clouds:
        volume_bounces = 0
    elif emissive_preview:
        volume_bounces = 1
    else:
        volume_bounces = preset.volume_bounces
    cycles.volume_bounces = volume_bounces
    # Cycles clamps sample values in scene-linear radiance.  The sky is in physical units
    # (W·m⁻²·sr⁻¹, a lit cloud ~10-20), so a fixed clamp would cut real light; the preset
    # states its clamps in display units and the film exposure converts them:
    # display = radiance · 2^exposure  =>  radiance clamp = display clamp · 2^-exposure.
    radiance_per_display = 2.0 ** -scene.view_settings.exposure
    cycles.sample_clamp_direct = preset.clamp_direct_display * radiance_per_display
    cycles.sample_clamp_indirect = preset.clamp_indirect_display * radiance_per_display
    cycles.use_light_tree = preset.light_tree
    # Null scattering (Cycles 5.0's default) builds a majorant grid of the volumes for
    # every render, a fixed cost that dominated small previews (docs/TRADEOFFS_CYCLES.md);
    # the preset decides, from those measurements.
    cycles.volume_biased = preset.volume_biased
    cycles.volume_step_rate = preset.volume_step_rate

    scene.view_settings.view_transform = preset.view_transform
    scene.view_settings.look = preset.look

    # The clouds' render clipping and material mode follow the quality level too.
    from . import cloud_objects
    clouds_updated = cloud_objects.apply_cloud_render_settings(
        scene, volume_clipping=preset.volume_clipping, emissive=emissive_preview)

    if hasattr(scene, "skyaddon"):
        # A preset file outside the three UI levels still renders; the UI keeps its level.
        if preset.name in {level[0] for level in properties.QUALITY_LEVELS}:
            scene.skyaddon.quality = preset.name
        scene.skyaddon.emissive_preview = bool(emissive_preview)

    return {
        "quality": preset.name,
        "engine": render.engine,
        "resolution": [render.resolution_x, render.resolution_y],
        "samples": cycles.samples,
        "adaptive_threshold": preset.adaptive_threshold,
        "denoise": bool(cycles.use_denoising),
        "max_bounces": cycles.max_bounces,
        "volume_bounces": cycles.volume_bounces,
        "clamp_direct": cycles.sample_clamp_direct,
        "clamp_indirect": cycles.sample_clamp_indirect,
        "exposure_ev": scene.view_settings.exposure,
        "light_tree": bool(cycles.use_light_tree),
        "view_transform": scene.view_settings.view_transform,
        "has_clouds": bool(has_clouds),
        "emissive_preview": bool(emissive_preview),
        "clouds_updated": clouds_updated,
        "sky_texture_width": preset.sky_texture_width,
        "volume_biased": bool(cycles.volume_biased),
        "volume_step_rate": float(cycles.volume_step_rate),
        "expected_render_time_s": preset.expected_render_time_s,
        "expected_rms_error": preset.expected_rms_error,
    }
