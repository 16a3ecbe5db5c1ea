"""Bake Clouds: every cloud proxy -> OpenVDB density (cached) -> Volume object + material."""
import bpy

from ..skyaddon import clouds
from ._common import progress_bar, report_failure


class SKYADDON_OT_bake_clouds(bpy.types.Operator):
    """Bake every cloud metaball and cloud field of the scene into density volumes"""
    bl_idname = "skyaddon.bake_clouds"
    bl_label = "Bake Clouds"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return context.scene is not None and hasattr(context.scene, "skyaddon")

    def execute(self, context):
        if not clouds.cloud_proxies(context.scene) and not clouds.cloud_fields(context.scene):
            # A deleted proxy's volume must not keep rendering: clean up before cancelling.
            removed = clouds.remove_orphan_volumes(context.scene)
            if removed:
                self.report({"INFO"}, f"Bake Clouds: removed {len(removed)} volume(s) of deleted clouds: "
                                      f"{', '.join(removed)}")
                return {"FINISHED"}
            self.report({"WARNING"}, "Bake Clouds: the scene has no clouds; use Add Cloud or Add Cloud Field first")
            return {"CANCELLED"}
        try:
            with progress_bar(context) as progress:
                results = clouds.bake_and_apply_clouds(context, progress=progress)
        except Exception as exc:
            return report_failure(self, "Bake Clouds", exc)
        reused = sum(1 for r in results if r["reused_cache"])
        voxels = sum(r["active_voxel_count"] for r in results)
        for note in (r["cache_note"] for r in results if r["cache_note"]):
            self.report({"WARNING"}, f"Bake Clouds: {note}")
        skipped = sum(f["skipped_outside_view"] + f["skipped_beyond_far"] for f in clouds.field_reports(context.scene))
        notes = [f["memory_message"] for f in clouds.field_reports(context.scene) if f["memory_message"]]
        self.report({"INFO"}, f"Bake Clouds: {len(results)} cloud(s), {reused} from cache, "
                              f"{voxels} active voxels" + (f", {skipped} field clouds out of view" if skipped else "")
                    + (f"; {notes[0]}" if notes else ""))
        return {"FINISHED"}
