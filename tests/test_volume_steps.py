"""Cycles' step cap from the scene's volumes (skyaddon/clouds/steps.py) against renders.

The cap is right when no segment inside a volume is stretched by it: the image rendered with
the cap set from the scene is bit-identical to the one rendered with Cycles' largest cap
(65 536), and a cap a few times smaller changes it (so the scene's segments do reach close to
the bound, and the comparison can see a stretched one).  The box of tests/cloud_box.py is seen
along its diagonal, the longest segments it has; tiny renders, 24×24 pixels, 8 samples.
"""
import math

import bpy
import mathutils
import numpy as np
import pytest

pytestmark = [pytest.mark.blender, pytest.mark.render]

import cloud_box  # noqa: E402
from addon_helpers import addon_module, enable_addon, render_image, reset_scene  # noqa: E402

RESOLUTION = 24


@pytest.fixture(scope="module")
def steps():
    enable_addon()
    return addon_module("skyaddon.clouds.steps")


@pytest.fixture()
def box_scene(tmp_path, steps):
    scene = reset_scene()
    box = cloud_box.build_scene(bpy, scene, cloud_box.density(0.01, log_sigma=1.0), tmp_path, RESOLUTION, 120.0)
    cloud_box.box_material(box, addon_module("skyaddon.clouds.materials"), "coefficients", "HG",
                           cloud_box.medium_of(addon_module("kernels.clouds").CloudMedium(), 0.9, 20.0, 0.85))
    camera = scene.camera
    diagonal = mathutils.Vector((1.0, 1.0, 1.0)).normalized()
    camera.location = -1000.0 * diagonal
    camera.rotation_euler = diagonal.to_track_quat("-Z", "Y").to_euler()
    camera.data.ortho_scale = 400.0
    scene.cycles.samples = 8
    scene.cycles.volume_bounces = 2
    scene.cycles.volume_biased = True
    scene.render.film_transparent = True
    return scene, box, tmp_path


def _change(scene, box, case):
    if case == "object-scale-2":
        box.scale = (2.0, 2.0, 2.0)          # voxels and box twice as large
    elif case == "object-space-step":
        box.scale = (2.0, 2.0, 2.0)
        box.data.render.space = "OBJECT"
        box.data.render.step_size = 2.5      # half a voxel, in object space: 5 m in the world
    elif case == "step-rate-0.5":
        scene.cycles.volume_step_rate = 0.5  # twice the steps
    bpy.context.view_layer.update()


def test_the_cap_follows_the_step_cycles_takes(box_scene, steps):
    """A uniformly scaled box keeps its cap (its voxels and its diagonal grow together); half
    the step rate, or a step of half a voxel, doubles it."""
    scene, box, _ = box_scene
    base = steps.volume_steps_needed(scene)
    assert 40.0 * math.sqrt(3.0) < base < 60.0 * math.sqrt(3.0)    # the 40-voxel box's diagonal
    for case, ratio in (("object-scale-2", 1.0), ("object-space-step", 2.0), ("step-rate-0.5", 2.0)):
        box.scale, box.data.render.space, box.data.render.step_size = (1.0, 1.0, 1.0), "WORLD", 0.0
        scene.cycles.volume_step_rate = 1.0
        _change(scene, box, case)
        assert steps.volume_steps_needed(scene) == pytest.approx(ratio * base, rel=1e-4), case


@pytest.mark.parametrize("case", ["voxel-step", "object-space-step", "step-rate-0.5"])
def test_the_cap_from_the_scene_stretches_no_segment(box_scene, steps, case):
    scene, box, folder = box_scene
    _change(scene, box, case)
    cap = steps.apply_volume_max_steps(scene)
    capped = render_image(scene, folder / f"{case}-cap.exr")
    scene.cycles.volume_max_steps = steps.MAX_STEPS
    largest = render_image(scene, folder / f"{case}-largest.exr")
    assert capped.max() > 0.0 and capped[..., 3].mean() > 0.2, "the box must fill the frame"
    assert np.array_equal(capped, largest), np.abs(capped - largest).max()
    scene.cycles.volume_max_steps = max(2, cap // 3)
    stretched = render_image(scene, folder / f"{case}-stretched.exr")
    assert not np.array_equal(stretched, largest), "a third of the cap must stretch the diagonal's segments"


def test_a_world_volume_keeps_cycles_default_and_a_hand_set_cap_is_kept_after_a_bake(box_scene, steps):
    scene, box, _ = box_scene
    assert steps.apply_volume_max_steps(scene) < steps.CYCLES_DEFAULT
    scene.cycles.volume_max_steps = 3000                      # the artist's own
    assert steps.apply_volume_max_steps(scene, only_if_ours=True) is None
    assert scene.cycles.volume_max_steps == 3000
    tree = scene.world.node_tree
    fog = tree.nodes.new("ShaderNodeVolumePrincipled")
    tree.links.new(fog.outputs[0], tree.nodes["World Output"].inputs["Volume"])
    assert steps.volume_steps_needed(scene) is None
    assert steps.apply_volume_max_steps(scene) == steps.CYCLES_DEFAULT
    assert steps.apply_volume_max_steps(scene, only_if_ours=True) == steps.CYCLES_DEFAULT


def test_no_volume_needs_no_steps_and_a_procedural_mesh_volume_its_tenth_of_the_box(box_scene, steps):
    scene, box, _ = box_scene
    bpy.data.objects.remove(box)
    assert steps.volume_steps_needed(scene) == 0.0
    assert steps.apply_volume_max_steps(scene) == steps.MIN_STEPS
    bpy.ops.mesh.primitive_cube_add(size=100.0)
    cube = bpy.context.active_object
    material = bpy.data.materials.new("Fog")
    tree = material.node_tree
    fog = tree.nodes.new("ShaderNodeVolumePrincipled")
    tree.links.new(fog.outputs[0], tree.nodes["Material Output"].inputs["Volume"])
    cube.data.materials.append(material)
    # Cycles steps a procedural volume by 1/10 of its mean box edge: the diagonal is √3·10 steps.
    assert steps.volume_steps_needed(scene) == pytest.approx(10.0 * math.sqrt(3.0))
