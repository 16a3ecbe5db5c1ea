"""The sky of every frame in Blender: a frame-change handler for viewport playback and F12 animations.

With *Sky Follows the Frame* (``scene.skyaddon.animate_sky``) each frame change gives the
sky the frame's sun:

* *Place and Time* with *Seconds per Frame* > 0 is a time-lapse whose every frame's sun is
  known in advance: its skies come from one :class:`.time_lapse.TimeLapseSky` over the
  scene's frame range (key elevations baked, the rest reused or interpolated within the sky
  tolerance; *Bake Time-Lapse* bakes the keys ahead with a progress bar, otherwise the first
  frame change does);
* any other sun (a keyframed Time of Day, a keyframed elevation, a lamp, From Sun Position)
  is baked when its inputs changed (the cached bake of *Bake Sky*: a sun seen before is not
  baked again).

:func:`frame_sky` is what the handler calls; handlers cannot report to the status bar, so
a failure is printed once per frame as ``skyaddon: sky for frame N: <reason>``.
"""
import hashlib
import json

import bpy

from .. import frame_handlers, sun_place
from .bake import bake_and_apply_sky
from .inputs import inputs_hash, sky_inputs
from .time_lapse import TimeLapseSky

_SEQUENCES = {}       # key of a scene's time-lapse → TimeLapseSky (one per scene kept)


def is_time_lapse(scene):
    settings = scene.skyaddon
    return settings.sun_source == sun_place.PLACE_TIME and settings.time_step_s > 0.0


def _sequence_key(scene):
    settings = scene.skyaddon
    # Every input but the sun (the zenith stands in for it) plus what sets each frame's sun.
    fields = {"sky": sky_inputs(scene, sun_dir=(0.0, 0.0, 1.0)),
              "place": [settings.latitude_deg, settings.longitude_deg, settings.altitude_m,
                        settings.north_offset_deg, settings.time_zone],
              "time": [settings.date_year, settings.date_month, settings.date_day, settings.time_of_day_h,
                       settings.time_step_s],
              "frames": [scene.frame_start, scene.frame_end]}
    return scene.name, hashlib.sha256(json.dumps(fields, sort_keys=True).encode()).hexdigest()[:16]


def time_lapse_sky(scene, progress=None):
    """The scene's :class:`TimeLapseSky` over its frame range (built once per input change)."""
    key = _sequence_key(scene)
    sequence = _SEQUENCES.get(key[0])
    if sequence is None or sequence[0] != key[1]:
        frames = range(scene.frame_start, scene.frame_end + 1)
        suns = [sun_place.place_time_sun(scene, frame) for frame in frames]
        sequence = (key[1], TimeLapseSky(scene, [s[0] for s in suns], [s[1] for s in suns], progress=progress))
        _SEQUENCES[key[0]] = sequence
    sequence[1].progress = progress
    return sequence[1]


def frame_sky(scene):
    """Give ``scene`` the sky of its current frame; returns the frame's report entry."""
    if is_time_lapse(scene) and scene.frame_start <= scene.frame_current <= scene.frame_end:
        sequence = time_lapse_sky(scene)
        sequence.scene = scene
        return sequence.apply(scene.frame_current - scene.frame_start)
    settings = scene.skyaddon
    if settings.sky_baked_hash and inputs_hash(sky_inputs(scene)) == settings.sky_baked_hash:
        return {"kind": "reuse", "rebaked": False}
    result = bake_and_apply_sky(scene)
    return dict(result, kind="bake", rebaked=not result["reused_cache"])


def _follows_the_frame(scene):
    settings = getattr(scene, "skyaddon", None)
    return settings is not None and settings.animate_sky


on_frame_change = frame_handlers.frame_handler("sky", _follows_the_frame)(frame_sky)


def register_handler():
    """Register :func:`on_frame_change`; return the action that removes it and forgets the time-lapses."""
    return frame_handlers.register(on_frame_change, _SEQUENCES.clear)
