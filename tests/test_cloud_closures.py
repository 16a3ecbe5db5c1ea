"""The cloud materials' two closure layouts against the single-scattering integral.

A cloud is built either as the plain material (skyaddon/clouds/materials.py ``_cloud_shader``:
Volume Scatter + Volume Absorption with Cycles' Mie phase, a Principled Volume with an HG one)
or as one Volume Coefficients closure (both branches of an aerial-perspective material,
``_coefficients_shader``).  Rendered with 0 volume
bounces, a box of cloud in a black world lit by one sun is single scattering, whose radiance and
opacity tests/cloud_box.py integrates on the grid (the radiative transfer equation to first
order).  Measured in docs/NUMERICS.md ("Clouds: the two closure layouts"): on a uniform box both
layouts are the same medium (within 0.03 % at 48×48, 64 samples); on a log-normal grid with
biased ray marching, the plain material loses extinction as the step grows (opacity −0.9 % at
one voxel, −1.9 % at two) while Coefficients stays within 0.3 %, and with null scattering both
agree with the integral.  Tiny renders: 24×24 pixels, 16 samples.
"""
import bpy
import numpy as np
import pytest

pytestmark = [pytest.mark.blender, pytest.mark.render]

import cloud_box  # noqa: E402
from addon_helpers import addon_module, enable_addon, render_image, reset_scene  # noqa: E402

RESOLUTION = 24
SAMPLES = 16
AZIMUTH_DEG = 120.0     # the sun to the side and behind: cos θ = −0.43
ALBEDO = 0.9
DIAMETER_UM = 20.0
G = 0.85


def _render(scene, path):
    return render_image(scene, path).astype(np.float64)


def _material(box, layout, phase, medium):
    cloud_box.box_material(box, addon_module("skyaddon.clouds.materials"), layout, phase, medium)


@pytest.fixture(scope="module")
def box_scene(tmp_path_factory):
    enable_addon()
    scene = reset_scene()
    folder = tmp_path_factory.mktemp("cloud_box")
    return scene, folder


def _setup(box_scene, grid, name):
    scene, folder = box_scene
    for obj in list(scene.objects):
        bpy.data.objects.remove(obj)
    sub = folder / name
    sub.mkdir(exist_ok=True)
    box = cloud_box.build_scene(bpy, scene, grid, sub, RESOLUTION, AZIMUTH_DEG)
    scene.cycles.samples = SAMPLES
    scene.cycles.volume_bounces = 0           # single scattering only
    scene.cycles.max_bounces = 4
    return scene, box, sub


def _medium():
    return cloud_box.medium_of(addon_module("kernels.clouds").CloudMedium(), ALBEDO, DIAMETER_UM, G)


@pytest.mark.parametrize("phase", ["MIE", "HG"])
def test_both_layouts_render_a_uniform_box_as_its_single_scattering(box_scene, phase):
    """τ = 1 through a uniform box: radiance and opacity of both layouts within 1 % of the
    integral (the medium and the phase are the same in both), with biased ray marching."""
    grid = cloud_box.density(0.005)
    scene, box, folder = _setup(box_scene, grid, f"uniform-{phase}")
    scene.cycles.volume_biased = True
    mu = cloud_box.cos_theta(AZIMUTH_DEG)
    p = cloud_box.mie_fit(mu, DIAMETER_UM) if phase == "MIE" else cloud_box.henyey_greenstein(mu, G)
    radiance, opacity = cloud_box.single_scattering(grid, RESOLUTION, AZIMUTH_DEG, ALBEDO, p,
                                                    supersample=2, steps_per_voxel=2)
    assert opacity.sum() > 0.3 * RESOLUTION ** 2 * 0.5, "the box must fill a good part of the frame"
    for layout in ("plain", "coefficients"):
        _material(box, layout, phase, _medium())
        image = _render(scene, folder / f"{layout}.exr")
        rendered = image[..., :3].mean(axis=-1).sum()
        assert rendered == pytest.approx(radiance.sum(), rel=0.01), (layout, rendered, radiance.sum())
        assert image[..., 3].sum() == pytest.approx(opacity.sum(), rel=0.01), layout


def test_coefficients_keeps_the_extinction_of_a_patchy_grid_at_the_field_step(box_scene):
    """A log-normal grid (σ_ln = 1) stepped by 2 voxels, as field clouds are at the preview
    level: the Coefficients closure (what camera rays of a hazed cloud see) keeps the opacity
    within 0.6 % and the radiance within 1.5 % of the integral (the plain material: −1.9 %
    opacity, measured in docs/NUMERICS.md)."""
    grid = cloud_box.density(0.005, log_sigma=1.0)
    scene, box, folder = _setup(box_scene, grid, "patchy")
    scene.cycles.volume_biased = True
    box.data.render.step_size = 2.0 * cloud_box.VOXEL_M
    p = cloud_box.henyey_greenstein(cloud_box.cos_theta(AZIMUTH_DEG), G)
    radiance, opacity = cloud_box.single_scattering(grid, RESOLUTION, AZIMUTH_DEG, ALBEDO, p,
                                                    supersample=2, steps_per_voxel=2)
    _material(box, "coefficients", "HG", _medium())
    coefficients = _render(scene, folder / "coefficients.exr")
    assert coefficients[..., 3].sum() == pytest.approx(opacity.sum(), rel=0.006)
    assert coefficients[..., :3].mean(axis=-1).sum() == pytest.approx(radiance.sum(), rel=0.015)
