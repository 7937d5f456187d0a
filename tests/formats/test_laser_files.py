"""laser.json and the truth stripes: geometry of the parameters, round trip, bad fields."""

import json
import math

import numpy as np
import pytest

from formats.errors import InputError
from formats.laser import Laser, read_laser, read_stripe, write_laser, write_stripe


def test_nominal_laser_is_a_plane_square_to_the_optical_axis_at_the_baseline():
    laser = Laser(baseline_m=0.03)
    np.testing.assert_allclose(laser.apex, [0, 0, 0.03])
    np.testing.assert_allclose(laser.axis, [0, 0, 1])
    assert laser.half_angle == pytest.approx(math.pi / 2)


def test_pitch_tilts_the_axis_toward_minus_y_and_yaw_toward_plus_x():
    pitched = Laser(baseline_m=0.03, pitch_deg=10).axis
    yawed = Laser(baseline_m=0.03, yaw_deg=10).axis
    np.testing.assert_allclose(
        pitched, [0, -math.sin(math.radians(10)), math.cos(math.radians(10))]
    )
    np.testing.assert_allclose(yawed, [math.sin(math.radians(10)), 0, math.cos(math.radians(10))])


def test_laser_json_round_trip_keeps_unknown_fields(tmp_path):
    laser = Laser(0.025, 170.0, 0.5, -0.3, (1e-4, -2e-4), extra={"model": "002 ring"})
    write_laser(tmp_path / "laser.json", laser)
    assert read_laser(tmp_path / "laser.json") == laser


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({}, "field 'baseline_m' missing"),
        ({"baseline_m": "3 cm"}, "field 'baseline_m' must be a finite number"),
        ({"baseline_m": -0.01}, "field 'baseline_m' must be > 0"),
        ({"baseline_m": 0.03, "opening_angle_deg": 360}, "field 'opening_angle_deg' must be in"),
        ({"baseline_m": 0.03, "offset_m": [0.0]}, "field 'offset_m' must be a list of 2"),
    ],
)
def test_bad_laser_json_is_one_line_naming_file_and_field(tmp_path, data, message):
    path = tmp_path / "laser.json"
    path.write_text(json.dumps(data))
    with pytest.raises(InputError, match=message) as err:
        read_laser(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_stripe_round_trip_and_missing_file(tmp_path):
    phi = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    points, pixels = (
        np.random.default_rng(0).random((8, 3)),
        np.random.default_rng(1).random((8, 2)),
    )
    write_stripe(tmp_path / "000003.npz", phi, points, pixels, phi < 3)
    back = read_stripe(tmp_path / "000003.npz")
    np.testing.assert_array_equal(back["points"], points)
    assert back["visible"].dtype == bool and back["visible"].sum() == 4
    with pytest.raises(InputError, match="missing"):
        read_stripe(tmp_path / "000004.npz")


def test_robot_steps_round_trip_and_bad_fields(tmp_path):
    from formats.steps import Steps, read_steps, write_steps

    path = tmp_path / "steps.json"
    write_steps(path, Steps(0.0005, np.arange(4) * 0.0005))
    back = read_steps(path)
    assert back.step_m == 0.0005 and back.positions_m.tolist() == [0, 0.0005, 0.001, 0.0015]
    path.write_text(json.dumps({"step_m": 0.0005, "positions_m": []}))
    with pytest.raises(InputError, match="field 'positions_m'"):
        read_steps(path)
    path.write_text(json.dumps({"step_m": "0.5 mm", "positions_m": [0]}))
    with pytest.raises(InputError, match="field 'step_m'"):
        read_steps(path)


def test_calibration_target_gives_the_stage_poses_and_refuses_bad_fields(tmp_path):
    from formats.laser import read_calibration_target

    path = tmp_path / "target.json"
    good = {
        "pipe": {"section": "round", "diameter_m": 0.076},
        "stages": {"positions_m": [0.01, 0.0105]},
    }
    path.write_text(json.dumps(good))
    target = read_calibration_target(path)
    assert target.diameter_m == 0.076 and target.pipe_from_cam(1)[2, 3] == 0.0105
    for bad, field in (
        ({**good, "pipe": {"diameter_m": -1}}, "pipe.diameter_m"),
        ({**good, "pipe": {"section": "box", "diameter_m": 0.07}}, "pipe"),
        ({**good, "stages": {"positions_m": []}}, "stages.positions_m"),
    ):
        path.write_text(json.dumps(bad))
        with pytest.raises(InputError, match=f"field '{field}'"):
            read_calibration_target(path)
