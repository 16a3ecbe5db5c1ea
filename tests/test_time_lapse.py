"""Time-lapses on the command line: ``--time START/END/STEP --location --tz``.

* parsing: the issue's interval becomes one frame per 30 s, each with its sun (NREL SPA)
  and its local time, in the request the cluster distributes;
* bad input: one clear error naming the option, exit status 2 (latitude 91, an unknown
  zone, an end before the start, a zero step, too many frames, --time without a place or
  with --frames);
* a real headless time-lapse (five tiny panorama frames at a high sun): three sky bakes
  (the model's two keys and the middle one that checks the model) and two interpolated
  frames, reported per frame; the world is turned to each frame's sun azimuth (the
  brightest sky column follows the sun).
"""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from addon_helpers import addon_module, enable_addon, read_image_file
from kernels import solar, sun_time

pytestmark = pytest.mark.blender
REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def cli():
    return enable_addon().skyaddon.cli


@pytest.fixture(scope="module")
def pipeline():
    enable_addon()
    return addon_module("skyaddon.pipeline")


def test_the_issues_time_lapse_parses_into_frames_with_their_sun(cli, pipeline):
    argv = ["render", "--time", "2026-06-21T19:30/2026-06-21T21:00/PT30S", "--location", "40.7128,-74.0060",
            "--tz", "America/New_York"]
    request = pipeline.RenderRequest.from_args(cli.parse_args(argv), argv)
    assert len(request.sun_frames) == 181
    first, last = request.sun_frames[0], request.sun_frames[-1]
    assert first["time"] == "2026-06-21T19:30:00-04:00" and last["time"] == "2026-06-21T21:00:00-04:00"
    when = sun_time.local_datetime(first["time"])
    assert (first["sun_elevation_deg"], first["sun_azimuth_deg"]) == solar.sun_position(40.7128, -74.006, when)
    assert request.sun_elevations_deg[0] > 8.0 > 0.0 > request.sun_elevations_deg[-1]   # a sunset
    assert request.place["time_zone"] == "America/New_York"
    # A place preset brings its zone; the north offset turns every azimuth.
    named = pipeline.RenderRequest.from_args(cli.parse_args(
        ["render", "--time", "2026-06-21T19:30", "--location", "new-york", "--north-offset", "-10"]))
    assert named.sun_frames[0]["sun_azimuth_deg"] == pytest.approx((first["sun_azimuth_deg"] - 10.0) % 360.0,
                                                                   abs=1e-3)   # the preset's 10 m altitude


@pytest.mark.parametrize("extra,message", [
    (["--time", "2026-06-21T19:30", "--location", "91,0", "--tz", "UTC"],
     "--location: latitude: must lie in [-90, 90], got 91.0"),
    (["--time", "2026-06-21T19:30", "--location", "40,-74", "--tz", "America/Gotham"],
     "--tz: unknown time zone 'America/Gotham'"),
    (["--time", "2026-06-21T21:00/2026-06-21T19:30/PT30S", "--location", "new-york"],
     "--time: the end 2026-06-21T19:30 is before the start 2026-06-21T21:00"),
    (["--time", "2026-06-21T19:30/2026-06-21T21:00/PT0S", "--location", "new-york"],
     "--time: the step must be longer than zero"),
    (["--time", "2026-06-01T00:00/2026-06-30T00:00/PT1M", "--location", "new-york"],
     "--time: 41761 frames (2.5056e+06 s in steps of 60 s) exceed the limit of 10000"),
    (["--time", "2026-03-08T02:30", "--location", "new-york"],
     "--time: 2026-03-08T02:30 does not exist in America/New_York"),
    (["--time", "2026-06-21T19:30"], "--location: required with --time"),
    (["--time", "2026-06-21T19:30", "--location", "40,-74"], "--tz: required with --location LAT,LON"),
    (["--time", "2026-06-21T19:30", "--location", "new-york", "--frames", "3,2"],
     "--time: cannot be combined with --frames"),
    (["--location", "new-york"], "--location: only used with --time"),
    (["--time", "2026-06-21T19:30", "--location", "gotham"], "--location: unknown place 'gotham'"),
])
def test_bad_time_lapses_exit_2_naming_the_option(cli, capsys, tmp_path, extra, message):
    status = cli.main(["render", "--out", str(tmp_path), *extra])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("skyaddon: error:")]
    assert status == 2 and len(lines) == 1, err
    assert message in lines[0], lines[0]


def _render(out, *extra):
    return subprocess.run([sys.executable, "-m", "skyaddon", "render", "--scene", "skyline-sunset", "--no-clouds",
                           "--camera", "panorama", "--width", "64", "--height", "32", "--samples", "1",
                           "--sky-texture-width", "128", "--sky-tolerance", "0.1",
                           "--time", "2026-06-21T12:00/2026-06-21T12:32/PT8M", "--location", "new-york",
                           "--out", str(out), *extra], cwd=REPO_ROOT, capture_output=True, text=True, timeout=600)


def test_a_headless_time_lapse_bakes_the_keys_and_interpolates_between(tmp_path):
    completed = _render(tmp_path / "a")
    assert completed.returncode == 0, completed.stderr[-3000:]
    report = json.loads((tmp_path / "a" / "skyline-sunset.json").read_text())
    frames = report["frames"]
    assert [f["time"] for f in frames] == [f"2026-06-21T12:{m:02d}:00-04:00" for m in (0, 8, 16, 24, 32)]
    kinds = [f["sky"]["kind"] for f in frames]
    assert kinds == ["bake", "interpolate", "bake", "interpolate", "bake"], kinds
    for i in (1, 3):
        sky = frames[i]["sky"]
        assert sky["bakes"] == [frames[i - 1]["sky"]["bakes"][0], frames[i + 1]["sky"]["bakes"][0]]
        assert sky["rebaked"] is False and 0.0 < sky["interpolation_t"] < 1.0
        assert sky["predicted_reuse_error"] <= sky["reuse_budget"]
    assert all(f["sky"]["rebaked"] for f in frames if f["sky"]["kind"] == "bake")
    summary = report["time_lapse"]
    assert (summary["frames"], summary["bake"], summary["interpolate"], summary["sky_bakes"]) == (5, 3, 2, 3)
    assert summary["model_keys"] == 2     # the middle bake is the model's check

    # The world turns with the sun: in the equirect panorama (centre = north, east a quarter to
    # the right) the brightest sky column of each frame lies at the sun's azimuth.
    for frame in frames:
        rgb = read_image_file(frame["outputs"]["exr"])[..., :3].astype(np.float64)
        height, width = rgb.shape[:2]
        band = rgb[height // 8: height // 2 - 2].sum(axis=(0, 2))       # 22°–79° elevation
        column_azimuth = ((np.arange(width) + 0.5) / width - 0.5) * 360.0 % 360.0
        brightest = column_azimuth[int(np.argmax(band))]
        offset = (brightest - frame["sun_azimuth_deg"] + 180.0) % 360.0 - 180.0
        assert abs(offset) <= 360.0 / width * 2.5, (frame["sun_azimuth_deg"], brightest)
