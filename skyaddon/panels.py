"""The Sky panels: the same four sections in the 3D Viewport sidebar (tab "Sky") and in
World properties — Sky, Sun, Clouds and Render — each with its bake button and status.

The draw functions only read properties and name operators; all work is in the
operators.  ``draw_*`` take a layout and a context so tests can run them against a
recording stand-in (``wm.call_panel`` crashes in background mode).
"""
import bpy

from ..kernels import solar
from . import clouds, convert, sky, sun_place
from . import quality as quality_presets

STATUS_TEXT = {
    "BAKED": ("Baked", "CHECKMARK"),
    "OUT_OF_DATE": ("Out of date", "ERROR"),
    "MISSING_FILE": ("Missing file", "ERROR"),
    "NOT_BAKED": ("Not baked", "INFO"),
}


def _status(layout, status):
    text, icon = STATUS_TEXT[status]
    layout.label(text=text, icon=icon)


def _multiple_scattering_text(settings, choice):
    """The multiple-scattering method the bake will use (tolerance choice or quality level),
    with its measured error from kernels/data/measured_sky_errors.toml."""
    multiple = sky.multiple_scattering_choice(settings.quality, choice)
    method = multiple["method"]
    name = {"off": "off (single scattering)", "fast": "fast (Hillaire 2020)",
            "accurate": f"accurate, {multiple['orders']} orders"}[method]
    error = sky.multiple_scattering_expected_error(method, multiple["orders"])
    measured = "" if error is None else f": measured error {100 * error:.2g} %"
    return f"Multiple scattering {name}{measured}"


def draw_sky(layout, context):
    settings = context.scene.skyaddon
    layout.use_property_split = True
    layout.use_property_decorate = False
    col = layout.column()
    col.prop(settings, "sky_model")
    if settings.sky_model == "PHYSICAL":
        col.prop(settings, "atmosphere_preset")
        sub = col.column(align=True)
        sub.prop(settings, "air_density")
        sub.prop(settings, "aerosol_density")
        sub.prop(settings, "ozone_density")
        col.prop(settings, "ground_albedo")
    else:
        col.prop(settings, "turbidity")
    col.prop(settings, "altitude_m")
    col.prop(settings, "texture_size")
    if settings.texture_size == "EXPLICIT":
        col.prop(settings, "texture_width")
    else:
        try:
            width, height = sky.texture_size(context.scene)
            col.label(text=f"Texture {width}×{height} (camera and resolution)", icon="IMAGE_DATA")
        except ValueError as exc:
            col.label(text=str(exc), icon="ERROR")
    col.prop(settings, "sky_tolerance")
    if settings.sky_model == "PHYSICAL":
        try:
            choice = sky.sky_quality_settings(settings.sky_tolerance) if settings.sky_tolerance > 0.0 else None
            if choice is not None:
                col.label(text=f"{choice['wavelengths']} wavelengths, {choice['view_steps']} steps, "
                               f"{choice['table']} table: measured error "
                               f"{100 * choice['expected_error']:.2g} %", icon="INFO")
            col.label(text=_multiple_scattering_text(settings, choice), icon="LIGHT_SUN")
        except ValueError as exc:
            col.label(text=str(exc), icon="ERROR")
    row = layout.row()
    row.operator("skyaddon.bake_sky", icon="WORLD")
    _status(row, sky.sky_status(context.scene))


def _lamp_angles(lamp):
    """(elevation_deg, azimuth_deg) the chosen lamp gives, in the kernel's convention."""
    return convert.sun_angles_deg(convert.lamp_sun_vector(lamp), "sun_lamp")


def _sun_label(col, angles, what):
    """One line with the sun that ``angles()`` gives, or the reason it cannot."""
    try:
        elevation, azimuth = angles()
    except ValueError as exc:
        col.label(text=" ".join(str(exc).split()), icon="ERROR")
        return
    col.label(text=f"{what}: elevation {elevation:.2f}°, azimuth {azimuth:.2f}°", icon="LIGHT_SUN")
    if elevation < solar.NIGHT_ELEVATION_DEG:
        col.label(text="Night: black sky, sun lamp off, nothing baked", icon="INFO")


def _draw_place_time(col, scene):
    settings = scene.skyaddon
    col.prop(settings, "location_preset")
    col.prop(settings, "latitude_deg")
    col.prop(settings, "longitude_deg")
    row = col.row(align=True)
    row.prop(settings, "date_year")
    row.prop(settings, "date_month")
    row.prop(settings, "date_day")
    col.prop(settings, "time_of_day_h")
    col.prop(settings, "time_zone")
    col.prop(settings, "north_offset_deg")
    col.prop(settings, "time_step_s")
    col.prop(settings, "animate_sky")
    try:
        when = sun_place.local_datetime(scene).strftime("%Y-%m-%d %H:%M:%S %Z")
    except ValueError:
        when = "Place and time"
    _sun_label(col, lambda: sun_place.place_time_sun(scene), when)
    if settings.time_step_s > 0.0:
        col.operator("skyaddon.bake_time_lapse", icon="TIME")


def draw_sun(layout, context):
    settings = context.scene.skyaddon
    layout.use_property_split = True
    layout.use_property_decorate = False
    col = layout.column()
    col.prop(settings, "sun_source")
    if settings.sun_source == "LAMP":
        col.prop(settings, "sun_lamp")
        if settings.sun_lamp is not None:
            elevation, azimuth = _lamp_angles(settings.sun_lamp)
            col.label(text=f"Elevation {elevation:.1f}°, azimuth {azimuth:.1f}°",
                      icon="LIGHT_SUN")
    elif settings.sun_source == sun_place.PLACE_TIME:
        _draw_place_time(col, context.scene)
    elif settings.sun_source == sun_place.SUN_POSITION:
        if not sun_place.sun_position_available():
            col.label(text="Sun Position extension not enabled", icon="ERROR")
        else:
            _sun_label(col, lambda: sun_place.sun_position_sun(context.scene), "Sun Position")
        col.prop(settings, "animate_sky")
    else:
        col.prop(settings, "sun_elevation_deg")
        col.prop(settings, "sun_azimuth_deg")
    sun = sky.find_sky_sun()
    if sun is not None and sun.type == "LIGHT":
        box = layout.box()
        box.label(text=f"{sun.name}: {sun.data.energy:.1f} W/m²", icon="LIGHT_SUN")
        box.prop(sun.data, "color")
        box.prop(sun.data, "angle")


def draw_clouds(layout, context):
    scene = context.scene
    settings = scene.skyaddon
    layout.use_property_split = True
    layout.use_property_decorate = False
    col = layout.column()
    col.prop(settings, "cloud_preset")
    col.prop(settings, "cloud_base_m")
    col.prop(settings, "cloud_size_m")
    col.prop(settings, "cloud_voxel_size_auto")
    if not settings.cloud_voxel_size_auto:
        col.prop(settings, "cloud_voxel_size_m")
    col.prop(settings, "cloud_phase")
    layout.operator("skyaddon.add_cloud", icon="ADD")
    proxies = clouds.cloud_proxies(scene)
    if not proxies:
        layout.label(text="No clouds: Add Cloud places one above the 3D cursor")
    for proxy in proxies:
        box = layout.box()
        row = box.row()
        row.label(text=proxy.name, icon="META_DATA")
        _status(row, clouds.cloud_status(proxy, scene))
        cloud = proxy.skyaddon_cloud
        box.prop(cloud, "preset")
        box.prop(cloud, "seed")
        box.prop(cloud, "voxel_size_auto")
        if cloud.voxel_size_auto:
            try:
                voxel = clouds.effective_voxel_size_m(proxy, scene)
                box.label(text=f"Voxel {voxel:.2f} m (about one pixel)", icon="INFO")
            except ValueError as exc:
                box.label(text=str(exc), icon="ERROR")
        else:
            box.prop(cloud, "voxel_size_m")
        box.prop(cloud, "density_scale")
    draw_fields(layout, context)
    row = layout.row()
    row.enabled = bool(proxies) or bool(clouds.cloud_fields(scene))
    row.operator("skyaddon.bake_clouds", icon="OUTLINER_OB_VOLUME")


def draw_fields(layout, context):
    """The Cloud Fields part of the Clouds section: Add Cloud Field, each field's status and
    last bake, and the active field's settings with Make Editable."""
    scene = context.scene
    layout.separator()
    layout.label(text="Cloud Fields", icon="OUTLINER_OB_POINTCLOUD")
    layout.operator("skyaddon.add_cloud_field", icon="ADD")
    fields = clouds.cloud_fields(scene)
    if not fields:
        layout.label(text="No fields: select a plane or an empty for the region, or add a 20 km one")
    active = context.active_object
    for field in fields:
        box = layout.box()
        row = box.row()
        row.label(text=field.name, icon="EMPTY_DATA" if field.type == "EMPTY" else "MESH_PLANE")
        _status(row, clouds.field_status(field, scene))
        try:
            spec = clouds.field_spec(field)
            box.label(text=f"{spec.region_size_m[0] / 1000:.1f} × {spec.region_size_m[1] / 1000:.1f} km",
                      icon="INFO")
        except ValueError as exc:
            box.label(text=str(exc), icon="ERROR")
        report = next((r for r in clouds.field_reports(scene) if r["field"] == field.name), None)
        if report is not None:
            box.label(text=f"{report['baked'] + report['reused']} clouds baked, {report['skipped_outside_view']} "
                           f"out of view, {report['skipped_beyond_far']} too far", icon="OUTLINER_OB_VOLUME")
            if report["memory_message"]:
                box.label(text=report["memory_message"], icon="ERROR")
        if field != active:
            continue
        settings = field.skyaddon_field
        for name in ("cloud_type", "coverage", "second_type", "second_weight", "size_min_m", "size_max_m",
                     "size_exponent", "spacing", "clustering", "shear_tilt_deg", "shear_azimuth_deg",
                     "base_altitude_m", "seed", "voxel_size_auto"):
            if name == "second_weight" and not settings.second_type:
                continue
            box.prop(settings, name)
        if not settings.voxel_size_auto:
            box.prop(settings, "voxel_size_m")
        box.operator("skyaddon.make_field_cloud_editable", icon="META_BALL")


def draw_render(layout, context):
    settings = context.scene.skyaddon
    layout.use_property_split = True
    layout.use_property_decorate = False
    col = layout.column()
    col.prop(settings, "quality")
    preset = None
    try:
        preset = quality_presets.load_quality(settings.quality)
    except quality_presets.QualityError as exc:
        col.label(text=str(exc), icon="ERROR")
    else:
        # The level's measured cost and accuracy (presets/quality/*.toml, [expected]).
        box = col.box()
        box.label(text=f"{preset.resolution_x}×{preset.resolution_y}, {preset.samples} samples, "
                       f"{preset.volume_bounces} volume bounces, "
                       f"{'biased' if preset.volume_biased else 'null-scattering'} volumes",
                  icon="SETTINGS")
        box.label(text=f"Measured: about {preset.expected_render_time_s:.0f} s on 2 CPU cores, "
                       f"RMS error {100 * preset.expected_rms_error:.1f} % of display white", icon="TIME")
    col.prop(settings, "emissive_preview")
    col.prop(settings, "aerial_perspective")
    if settings.aerial_perspective == "AUTO":
        col.prop(settings, "aerial_tolerance")
    if settings.aerial_state:
        col.label(text=settings.aerial_state, icon="INFO")
    if preset is not None:
        # Setup Render changes the scene's resolution too: say so before the click.
        render = context.scene.render
        layout.label(text=f"Setup Render sets the resolution to {preset.resolution_x}×{preset.resolution_y} "
                          f"(now {render.resolution_x}×{render.resolution_y})", icon="INFO")
    layout.operator("skyaddon.setup_render", icon="RENDER_STILL")
    col = layout.column()
    col.prop(context.scene.view_settings, "exposure")


SECTIONS = (
    ("sky", "Sky", draw_sky),
    ("sun", "Sun", draw_sun),
    ("clouds", "Clouds", draw_clouds),
    ("render", "Render Quality", draw_render),
)


def _panel_class(space, key, label, draw_function, order):
    """One panel class for a section in the viewport sidebar or World properties."""
    if space == "VIEW3D":
        attrs = {"bl_space_type": "VIEW_3D", "bl_region_type": "UI", "bl_category": "Sky"}
    else:
        attrs = {"bl_space_type": "PROPERTIES", "bl_region_type": "WINDOW",
                 "bl_context": "world"}

    def draw(self, context):
        draw_function(self.layout, context)

    @classmethod
    def poll(cls, context):
        return context.scene is not None and hasattr(context.scene, "skyaddon")

    attrs.update({
        "bl_idname": f"{space}_PT_skyaddon_{key}",
        "bl_label": label if space == "VIEW3D" or key != "sky" else "Sky Addon",
        "bl_order": order,
        "bl_options": set() if key in ("sky", "sun") else {"DEFAULT_CLOSED"},
        "draw": draw,
        "poll": poll,
        "draw_section": staticmethod(draw_function),
    })
    return type(f"{space}_PT_skyaddon_{key}", (bpy.types.Panel,), attrs)


CLASSES = tuple(_panel_class(space, key, label, function, order)
                for space in ("VIEW3D", "WORLD")
                for order, (key, label, function) in enumerate(SECTIONS))
