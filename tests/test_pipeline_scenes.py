"""The default scenes' specs and the procedural city (pure Python: no Blender data built).

What is checked is fixed by the issue or by geometry: the skyline scene has its sun low
in the west and 3–5 clouds in view, buildings stay inside their blocks (so the streets
stay free), heights respect the spec's range, box faces point outward, and every bad
field is refused with its name.
"""
import re
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from addon_helpers import addon_module, enable_addon

enable_addon()
city_layout = addon_module("skyaddon.scenes.city")
scene_spec = addon_module("skyaddon.scenes.spec")


def _heading_deg(vector):
    """Compass azimuth (clockwise from north = +Y, east = +X) of a horizontal direction."""
    return math.degrees(math.atan2(vector[0], vector[1])) % 360.0


def _angle_between_deg(a, b):
    return abs((a - b + 180.0) % 360.0 - 180.0)


@pytest.mark.parametrize("name", scene_spec.list_scenes())
def test_every_builtin_scene_parses(name):
    spec = scene_spec.load_scene_spec(name)
    assert spec.name == name
    # Placed clouds (the default scenes) or a cloud field (the field scenes), not both.
    assert 3 <= len(spec.clouds) <= 5 or (len(spec.fields) == 1 and not spec.clouds)
    assert spec.city.height_max_m > spec.city.height_min_m


def test_field_scenes_hold_their_types():
    # The scenes of README's cloud field images, each with the types its name promises.
    expected = {"cumulus-field-afternoon": {"cumulus"}, "stratocumulus-sunset": {"stratocumulus"},
                "cirrus-and-cumulus": {"cirrus", "cumulus"}}
    for name, types in expected.items():
        spec = scene_spec.load_scene_spec(name)
        assert {t for t, _ in spec.fields[0].types} == types


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d["fields"][0].update(coverage=1.5), "fields[0].coverage"),
    (lambda d: d["fields"][0].update(region_size_m=[0.0, 1000.0]), "fields[0].region_size_m"),
    (lambda d: d["fields"][0].update(size_min_m=900.0, size_max_m=400.0), "fields[0].size_min_m"),
    (lambda d: d["fields"][0]["types"].update(nimbus=1.0), "fields[0].types"),
    (lambda d: d["fields"][0].update(colour="grey"), "fields[0].colour"),
])
def test_bad_field_entries_are_refused_by_name(mutate, field):
    import tomllib
    with open(scene_spec.PRESET_DIR + "/cumulus-field-afternoon.toml", "rb") as handle:
        data = tomllib.load(handle)
    mutate(data)
    with pytest.raises(scene_spec.SceneSpecError, match=rf"^cumulus-field-afternoon\.toml: {re.escape(field)}"):
        scene_spec.parse_scene_spec(data, label="cumulus-field-afternoon.toml")


def test_builtin_scenes_are_the_three_of_the_issue():
    assert {"skyline-sunset", "midday", "twilight"} <= set(scene_spec.list_scenes())


def test_skyline_sunset_has_the_sun_low_in_the_west_and_in_view():
    spec = scene_spec.load_scene_spec("skyline-sunset")
    assert 0.0 < spec.sky.sun_elevation_deg <= 10.0
    # West is azimuth 270 degrees; "in the west" = within 45 degrees of it.
    assert _angle_between_deg(spec.sky.sun_azimuth_deg, 270.0) <= 45.0
    # The camera looks toward the sunset: the sun's azimuth lies inside the horizontal
    # field of view (half-angle atan(sensor / 2 / focal length)).
    camera = spec.camera
    view = np.subtract(camera.look_at_m, camera.location_m)
    half_fov = math.degrees(math.atan(camera.sensor_width_mm / 2.0 / camera.focal_length_mm))
    assert _angle_between_deg(_heading_deg(view), spec.sky.sun_azimuth_deg) < half_fov
    # Every cloud is in front of the camera within the horizontal field of view and
    # above cloud-base heights of fair-weather cumulus (about 0.5-3 km).
    for cloud in spec.clouds:
        to_cloud = np.subtract(cloud.location_m, camera.location_m)
        assert _angle_between_deg(_heading_deg(to_cloud), _heading_deg(view)) < half_fov
        assert 500.0 <= cloud.location_m[2] <= 3000.0


def test_variants_move_the_sun():
    assert scene_spec.load_scene_spec("midday").sky.sun_elevation_deg >= 30.0
    twilight = scene_spec.load_scene_spec("twilight")
    assert -18.0 <= twilight.sky.sun_elevation_deg < 0.0   # civil/nautical twilight
    assert twilight.city.lit_window_fraction > 0.0


def _minimal():
    return {"name": "t", "clouds": [{"preset": "cumulus-humilis", "location_m": [0, 0, 1500]}]}


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d.setdefault("sky", {}).update(sun_elevation_deg=120), "sky.sun_elevation_deg"),
    (lambda d: d.setdefault("sky", {}).update(model="disco"), "sky.model"),
    (lambda d: d.setdefault("sky", {}).update(ground_albedo=-0.1), "sky.ground_albedo"),
    (lambda d: d.setdefault("sky", {}).update(sun_elevation=5), "sky.sun_elevation"),
    (lambda d: d.setdefault("city", {}).update(height_min_m=50, height_max_m=20), "city.height_max_m"),
    (lambda d: d.setdefault("city", {}).update(blocks_x=2.5), "city.blocks_x"),
    (lambda d: d.setdefault("city", {}).update(setback_m=40), "city.setback_m"),
    (lambda d: d.setdefault("city", {}).update(downtown_centers_m=[[1, 2, 3]]), "city.downtown_centers_m"),
    (lambda d: d.setdefault("camera", {}).update(location_m=[0, 0]), "camera.location_m"),
    (lambda d: d.setdefault("camera", {}).update(location_m=[1, 2, 3], look_at_m=[1, 2, 3]),
     "camera.look_at_m"),
    (lambda d: d["clouds"][0].update(voxel_size_m=-2.0), "clouds[0].voxel_size_m"),
    (lambda d: d["clouds"][0].update(size_m=0.0), "clouds[0].size_m"),
    (lambda d: d["clouds"][0].pop("location_m"), "clouds[0].location_m"),
    (lambda d: d.update(colour="red"), "colour"),
])
def test_bad_fields_are_refused_by_name(mutate, field):
    data = _minimal()
    mutate(data)
    with pytest.raises(scene_spec.SceneSpecError) as raised:
        scene_spec.parse_scene_spec(data, label="t.toml")
    assert f"t.toml: {field}:" in str(raised.value)


def test_unknown_scene_lists_the_known_ones():
    with pytest.raises(scene_spec.SceneSpecError, match="unknown scene 'atlantis'.*skyline-sunset"):
        scene_spec.load_scene_spec("atlantis")


def test_with_sun_refuses_impossible_elevations():
    spec = scene_spec.load_scene_spec("skyline-sunset")
    assert spec.with_sun(elevation_deg=-4.0).sky.sun_elevation_deg == -4.0
    assert spec.with_sun(azimuth_deg=-90.0).sky.sun_azimuth_deg == 270.0
    with pytest.raises(scene_spec.SceneSpecError, match="sky.sun_elevation_deg"):
        spec.with_sun(elevation_deg=91.0)


city_specs = st.builds(
    scene_spec.CitySpec,
    seed=st.integers(0, 2**32),
    blocks_x=st.integers(1, 5),
    blocks_y=st.integers(1, 4),
    block_size_m=st.floats(20.0, 300.0),
    street_width_m=st.floats(0.0, 40.0),
    lots_per_block=st.integers(1, 3),
    setback_m=st.floats(0.0, 3.0),
    height_min_m=st.floats(1.0, 50.0),
    height_max_m=st.floats(50.0, 600.0),
    downtown_radius_m=st.floats(1.0, 2000.0),
    downtown_centers_m=st.lists(st.tuples(st.floats(-500, 500), st.floats(-500, 500)),
                                min_size=1, max_size=3).map(tuple),
    tier_probability=st.floats(0.0, 1.0),
)


@settings(max_examples=60, deadline=None)
@given(city_specs)
def test_buildings_stay_inside_their_blocks_and_height_range(city):
    layout = city_layout.layout_city(city)
    lots = city.lots_per_block ** 2
    assert layout.building_count == city.blocks_x * city.blocks_y * lots
    boxes = layout.boxes
    assert np.all(np.isfinite(boxes))
    cx, cy, sx, sy, z0, z1 = boxes.T
    assert np.all(sx > 0) and np.all(sy > 0) and np.all(z1 > z0) and np.all(z0 >= 0)
    heights = layout.heights_m
    assert np.all(heights >= city.height_min_m - 1e-9)
    assert np.all(heights <= city.height_max_m + 1e-9)
    # Each box lies inside one block, set back from its edge: the streets stay free.
    bx, by, bsx, bsy = layout.blocks.T
    inside = ((np.abs(cx[:, None] - bx[None]) + sx[:, None] / 2 <= bsx[None] / 2 - city.setback_m + 1e-6)
              & (np.abs(cy[:, None] - by[None]) + sy[:, None] / 2 <= bsy[None] / 2 - city.setback_m + 1e-6))
    assert np.all(inside.sum(axis=1) == 1)
    # The blocks themselves lie inside the city's extent, with streets between them.
    ex, ey = layout.extent_m
    assert np.all(np.abs(bx) + bsx / 2 <= ex / 2 + 1e-6)
    assert np.all(np.abs(by) + bsy / 2 <= ey / 2 + 1e-6)


@settings(max_examples=40, deadline=None)
@given(city_specs)
def test_tiers_sit_on_their_base_and_are_narrower(city):
    layout = city_layout.layout_city(city)
    owner = layout.building_of_box
    for building in np.unique(owner):
        parts = layout.boxes[owner == building]
        parts = parts[np.argsort(parts[:, 4])]
        assert parts[0, 4] == 0.0                      # the lowest part stands on the ground
        for lower, upper in zip(parts[:-1], parts[1:]):
            assert upper[4] == pytest.approx(lower[5])  # no gap and no overlap in height
            assert upper[2] < lower[2] and upper[3] < lower[3]
            assert upper[5] > 100.0                      # tiers only on buildings over 100 m


def test_same_seed_same_city_other_seed_other_city():
    city = scene_spec.load_scene_spec("skyline-sunset").city
    first = city_layout.layout_city(city)
    again = city_layout.layout_city(city)
    np.testing.assert_array_equal(first.boxes, again.boxes)
    other = city_layout.layout_city(scene_spec.CitySpec(**{**city.__dict__, "seed": city.seed + 1}))
    assert not np.array_equal(first.boxes, other.boxes)


def test_skyline_has_towers_and_low_rise():
    """The downtown profile: a tall core and a low periphery, like the reference photo."""
    spec = scene_spec.load_scene_spec("skyline-sunset")
    heights = city_layout.layout_city(spec.city).heights_m
    assert heights.max() > 0.6 * spec.city.height_max_m
    assert np.median(heights) < 0.35 * spec.city.height_max_m
    assert heights.std() > 0.1 * spec.city.height_max_m


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-100, 100), st.floats(-100, 100), st.floats(0.5, 50),
                          st.floats(0.5, 50), st.floats(0, 100), st.floats(0.5, 100)),
                min_size=1, max_size=6))
def test_box_faces_point_outward_and_cover_the_walls(raw):
    boxes = np.array([(x, y, sx, sy, z0, z0 + h) for x, y, sx, sy, z0, h in raw])
    vertices, faces = city_layout.box_mesh(boxes)
    assert vertices.shape == (8 * len(boxes), 3) and faces.shape == (5 * len(boxes), 4)
    for index, face in enumerate(faces):
        box = boxes[index // 5]
        quad = vertices[face]
        normal = np.cross(quad[1] - quad[0], quad[2] - quad[0])
        area = np.linalg.norm(normal)
        assert area > 0
        centre = np.array([box[0], box[1], (box[4] + box[5]) / 2])
        assert np.dot(normal, quad.mean(axis=0) - centre) > 0   # outward
    # Four walls + roof: the total area is the box's lateral area plus its top.
    for index, box in enumerate(boxes):
        quads = vertices[faces[5 * index:5 * index + 5]]
        area = sum(np.linalg.norm(np.cross(q[1] - q[0], q[3] - q[0])) for q in quads)
        sx, sy, h = box[2], box[3], box[5] - box[4]
        assert area == pytest.approx(2 * (sx + sy) * h + sx * sy, rel=1e-9)
