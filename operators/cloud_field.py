"""Add Cloud Field and Make Editable: a population of clouds over a region, and one of its
clouds turned into an ordinary metaball proxy."""
import bpy
from bpy.props import FloatProperty, IntProperty, StringProperty

from ..skyaddon import clouds, ranges
from ._common import report_failure


class SKYADDON_OT_add_cloud_field(bpy.types.Operator):
    """Make the selected empty or plane a cloud field (its box in x and y is the region), or
    add a 20 km field at the 3D cursor"""
    bl_idname = "skyaddon.add_cloud_field"
    bl_label = "Add Cloud Field"
    bl_options = {"REGISTER", "UNDO"}

    # No hard limits here: a value out of range is refused with its name by the field's own
    # check (Blender would clamp it silently).  Sizes 0 = the type's default.
    cloud_type: StringProperty(name="Type", default="", description="Cloud type; empty = cumulus")
    second_type: StringProperty(name="Second Type", default="",
                                description="Optional second type of the mix (altocumulus, cirrus, ...)")
    second_weight: FloatProperty(name="Weight", default=0.5, soft_min=0.0, soft_max=10.0,
                                 description="Coverage share of the second type relative to the first (1)")
    coverage: FloatProperty(name="Coverage", default=ranges.DEFAULT_FIELD_COVERAGE, soft_min=0.0, soft_max=1.0,
                            description="Fraction of the region covered by cloud seen from below")
    size_min_m: FloatProperty(name="Smallest", default=0.0, soft_min=0.0, unit="LENGTH",
                              description="Smallest cloud size in metres; 0 = the type's default")
    size_max_m: FloatProperty(name="Largest", default=0.0, soft_min=0.0, unit="LENGTH",
                              description="Largest cloud size in metres; 0 = the type's default")
    shear_tilt_deg: FloatProperty(name="Shear Tilt", default=0.0, soft_min=0.0, soft_max=60.0,
                                  description="Tilt of the clouds with height (wind shear) in degrees")
    shear_azimuth_deg: FloatProperty(name="Shear Direction", default=90.0, soft_min=0.0, soft_max=360.0,
                                     description="Direction the tops lean to, clockwise from north, degrees")
    seed: IntProperty(name="Seed", default=0, description="Seed of the field")

    @classmethod
    def poll(cls, context):
        return context.scene is not None and hasattr(context.scene, "skyaddon")

    def execute(self, context):
        active = context.active_object
        region = active if (active is not None and active.select_get() and active.type in ("EMPTY", "MESH")
                            and not active.skyaddon_field.is_field) else None
        settings = {key: getattr(self, key) for key in ("second_type", "second_weight", "coverage", "size_min_m",
                                                        "size_max_m", "shear_tilt_deg", "shear_azimuth_deg", "seed")}
        if self.cloud_type:
            settings["cloud_type"] = self.cloud_type
        try:
            obj = clouds.add_cloud_field(context, region_object=region, **settings)
            spec = clouds.field_spec(obj)
        except Exception as exc:
            return report_failure(self, "Add Cloud Field", exc)
        width, depth = spec.region_size_m
        self.report({"INFO"}, f"Add Cloud Field: {obj.name!r} over {width / 1000:.1f} × {depth / 1000:.1f} km, "
                              f"coverage {spec.coverage:.2f}; Bake Clouds bakes it")
        return {"FINISHED"}


class SKYADDON_OT_make_field_cloud_editable(bpy.types.Operator):
    """Turn a cloud of the active cloud field (by name, or the one nearest the 3D cursor)
    into a metaball proxy you can edit like any cloud; the field leaves it out"""
    bl_idname = "skyaddon.make_field_cloud_editable"
    bl_label = "Make Editable"
    bl_options = {"REGISTER", "UNDO"}

    cloud: StringProperty(name="Cloud", default="", description="Cloud name (cloud-0012); empty = nearest "
                                                                 "the 3D cursor")

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        return obj is not None and obj.skyaddon_field.is_field

    def execute(self, context):
        field = context.active_object
        cursor = context.scene.cursor.location
        try:
            proxy = clouds.make_editable(context, field, self.cloud, near_m=(cursor.x, cursor.y))
        except Exception as exc:
            return report_failure(self, "Make Editable", exc)
        self.report({"INFO"}, f"Make Editable: {proxy.name!r} ({len(proxy.data.elements)} elements) "
                              f"left the field {field.name!r}")
        return {"FINISHED"}
