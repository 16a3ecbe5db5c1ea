"""Cycles settings from a quality level: the only writer of the render resolution and the
render settings.  Both functions take a :class:`.quality.QualityPreset` (load it once with
``quality.load_quality``), never a name.

* :func:`apply_resolution` — the render size: the level's, or the open file's own
  (``keep_file_size``), with ``width``/``height`` overrides; it also records the level in
  ``scene.skyaddon.quality``.  Run it before Bake Sky: an *Auto* sky texture is sized from
  the camera and this resolution.
* :func:`apply_quality` — samples, bounces, denoising, clamps, volume integrator and the
  step cap the scene's volumes need (:mod:`.clouds.steps`, which a bake also updates), view
  transform, and the clouds' clipping and material mode; run it after Bake Sky, because
  the clamps follow the film exposure the sky bake sets;
* :func:`apply_device` — the Cycles device (CPU, or the GPU the pipeline found);
* :func:`apply_compositing` — the compositor node group, the render passes it reads and
  the mist that measures surface coverage (aerial perspective, :mod:`.aerial`).

Only render settings change here; the scene's objects, worlds and materials stay as they
are, except that the emissive fast preview switches the add-on's own cloud materials.
The volume integrator (biased ray marching or null scattering) is the preset's, chosen
from docs/TRADEOFFS_CYCLES.md.  Volume bounces are 0 when the scene has no clouds: a
bounce budget for volumes costs time on every path even when no volume is hit (Cycles'
default is 0 as well).
"""
import bpy

from . import convert, properties
from .clouds import apply_cloud_render_settings, apply_volume_max_steps
from .quality import QualityPreset


def scene_has_clouds(scene):
    """True when a Volume object of the scene is visible in renders."""
    return any(obj.type == "VOLUME" and not obj.hide_render for obj in scene.objects)


def _check(scene, preset):
    if not isinstance(scene, bpy.types.Scene):
        raise TypeError(f"scene: expected a bpy Scene, got {scene!r}")
    if not isinstance(preset, QualityPreset):
        raise TypeError(f"preset: expected a QualityPreset (quality.load_quality), got {preset!r}")


def _record_level(scene, preset):
    # A preset file outside the levels the UI lists still renders; the UI keeps its level.
    if hasattr(scene, "skyaddon") and preset.name in {level[0] for level in properties.QUALITY_LEVELS}:
        scene.skyaddon.quality = preset.name


def apply_resolution(scene, preset, *, keep_file_size=False, width=0, height=0):
    """Set the render size: ``preset``'s, or the scene's own with ``keep_file_size`` (an open
    .blend); one of ``width``/``height`` scales the other to keep the aspect ratio, both set
    it exactly.  Returns ``(width, height)`` in pixels, at 100 %."""
    _check(scene, preset)
    render = scene.render
    if not keep_file_size:
        render.resolution_x = preset.resolution_x
        render.resolution_y = preset.resolution_y
    if width or height:
        aspect = render.resolution_y / render.resolution_x
        render.resolution_x = width or max(1, round(height / aspect))
        render.resolution_y = height or max(1, round(width * aspect))
    render.resolution_percentage = 100
    _record_level(scene, preset)
    return render.resolution_x, render.resolution_y


def apply_quality(scene, preset, *, emissive_preview=False, has_clouds=None, resolution=True, samples=0,
                  all_threads=False):
    """Configure Cycles on ``scene`` for the quality level; returns what was set.

    ``resolution``: also apply the level's render size (:func:`apply_resolution`); the
    headless pipeline passes False, having set the size before the sky bake.
    ``samples`` > 0 overrides the level's sample count; ``all_threads`` renders on every
    core (Blender's automatic thread count).
    ``emissive_preview`` switches the add-on's cloud materials to the self-lit
    approximation (see :mod:`.clouds.materials`) and renders them with a single
    volume bounce; otherwise the physical materials and the preset's bounces are used.
    """
    _check(scene, preset)
    if has_clouds is None:
        has_clouds = scene_has_clouds(scene)

    render = scene.render
    render.engine = "CYCLES"
    if resolution:
        apply_resolution(scene, preset)

    if all_threads:
        render.threads_mode = "AUTO"

    cycles = scene.cycles
    cycles.samples = preset.samples
    cycles.use_adaptive_sampling = preset.adaptive_threshold > 0.0
    if cycles.use_adaptive_sampling:
        cycles.adaptive_threshold = preset.adaptive_threshold
        cycles.adaptive_min_samples = preset.adaptive_min_samples
    if samples:
        cycles.samples = int(samples)
        cycles.adaptive_min_samples = min(cycles.adaptive_min_samples, int(samples))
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
    # states its clamps in display units and the film exposure converts them.
    exposure = scene.view_settings.exposure
    cycles.sample_clamp_direct = convert.display_to_radiance(preset.clamp_direct_display, exposure)
    cycles.sample_clamp_indirect = convert.display_to_radiance(preset.clamp_indirect_display, exposure)
    cycles.use_light_tree = preset.light_tree
    # Null scattering (Cycles 5.0's default) builds a majorant grid of the volumes for
    # every render, a fixed cost that dominated small previews (docs/TRADEOFFS_CYCLES.md);
    # the preset decides, from those measurements.
    cycles.volume_biased = preset.volume_biased
    cycles.volume_step_rate = preset.volume_step_rate

    scene.view_settings.view_transform = preset.view_transform
    scene.view_settings.look = preset.look

    # The clouds' render clipping and material mode follow the quality level too.
    clouds_updated = apply_cloud_render_settings(
        scene, volume_clipping=preset.volume_clipping, emissive=emissive_preview)
    max_steps = apply_volume_max_steps(scene)

    _record_level(scene, preset)
    if hasattr(scene, "skyaddon"):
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
        "volume_max_steps": int(max_steps),
        "expected_render_time_s": preset.expected_render_time_s,
        "expected_rms_error": preset.expected_rms_error,
    }


AERIAL_PASSES = ("use_pass_position", "use_pass_environment", "use_pass_mist", "use_pass_z")
MIST_DEPTH_M = 1e30
"""Mist from 0 to 10³⁰ m, linear: every surface's mist is ~0, so 1 − Mist is the share of a
pixel's samples that hit a surface (Cycles averages the mist over samples, and writes 1
for the background and for light that reached no surface)."""


def apply_compositing(scene, build_group):
    """Enable the passes the aerial-perspective compositor reads (position, environment, mist,
    depth) on every view layer and the mist that measures surface coverage on the scene's
    world, then make ``build_group()`` (called once the passes exist, so its Render Layers
    node has their outputs) the scene's compositor; returns what was set.  ``build_group``
    None only clears ``scene.compositing_node_group`` (the caller checks it is its own)."""
    if build_group is None:
        scene.compositing_node_group = None
        return {"compositor": None}
    for view_layer in scene.view_layers:
        for name in AERIAL_PASSES:
            setattr(view_layer, name, True)
    if scene.world is not None:
        mist = scene.world.mist_settings
        mist.start = 0.0
        mist.depth = MIST_DEPTH_M
        mist.falloff = "LINEAR"
    node_group = build_group()
    scene.compositing_node_group = node_group
    scene.render.use_compositing = True
    return {"compositor": node_group.name, "passes": [name[len("use_pass_"):] for name in AERIAL_PASSES]}


def apply_device(scene, gpu):
    """Render on the CPU (``gpu`` None) or on the GPU devices ``pipeline.device.find_gpu``
    enabled; returns what was set."""
    if gpu is None:
        scene.cycles.device = "CPU"
        return {"device": "CPU"}
    scene.cycles.device = "GPU"
    return {"device": "GPU", **gpu}
