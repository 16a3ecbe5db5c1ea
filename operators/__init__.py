"""bpy operators of skyaddon: thin wrappers that gather inputs, call kernels/ and update Blender data.

Each is undoable (``{'REGISTER', 'UNDO'}``), shows ``window_manager.progress_*`` on long
work and reports every failure with ``self.report``; the work itself lives in
``skyaddon/sky/``, ``skyaddon/clouds/`` and ``skyaddon/render_setup.py`` so the headless
pipeline runs exactly the same code.

May import ``bpy`` and the public names of ``skyaddon`` modules (no leading underscore);
nothing of the add-on imports the operators except ``skyaddon.registration``.
"""
from .add_cloud import SKYADDON_OT_add_cloud
from .bake_clouds import SKYADDON_OT_bake_clouds
from .bake_sky import SKYADDON_OT_bake_sky
from .bake_time_lapse import SKYADDON_OT_bake_time_lapse
from .cloud_field import SKYADDON_OT_add_cloud_field, SKYADDON_OT_make_field_cloud_editable
from .setup_render import SKYADDON_OT_setup_render

CLASSES = (SKYADDON_OT_bake_sky, SKYADDON_OT_bake_time_lapse, SKYADDON_OT_add_cloud, SKYADDON_OT_add_cloud_field,
           SKYADDON_OT_make_field_cloud_editable, SKYADDON_OT_bake_clouds, SKYADDON_OT_setup_render)
