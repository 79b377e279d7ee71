"""Gait files `zmp-pathfollow-gait/1`: exact round trip, path derivatives, and errors naming file and key."""
from __future__ import annotations

import copy
import json
import re
from pathlib import Path

import numpy as np
import pytest

from zmp_pathfollow.description import ROLES, RobotDescription
from zmp_pathfollow.errors import GaitError
from zmp_pathfollow.gait import (
    DEFAULT_GAIT,
    FORMAT,
    FORMAT_V2,
    FootRotation,
    Gait,
    gait_from_dict,
    load_gait,
    save_gait,
)


def _valid() -> dict:
    return {
        "format": FORMAT,
        "description": "test gait",
        "joint_path": {
            "basis": "monomial",
            "coefficients": {role: [0.1 * (i + 1), -0.2, 0.3, 0.05 * i, -0.1 + 0.01 * i]
                             for i, role in enumerate(ROLES)},
        },
        "zmp_path": {"start": -0.02, "end": 0.12},
    }


def _write(tmp_path: Path, obj: object, name: str = "g.json") -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(obj))
    return path


def _error(tmp_path: Path, obj: object) -> GaitError:
    path = _write(tmp_path, obj)
    with pytest.raises(GaitError) as info:
        load_gait(path)
    assert str(path) in str(info.value), "the error names the file"
    assert info.value.path == str(path)
    return info.value


def test_round_trip_is_exact_and_keeps_each_roles_degree(tmp_path):
    obj = _valid()
    obj["joint_path"]["coefficients"]["swing_ankle"] = [0.7, -0.3]  # degree 1 next to degree 4
    gait = load_gait(_write(tmp_path, obj))
    assert gait.degrees == (4, 4, 4, 4, 4, 1)
    out = tmp_path / "out.json"
    save_gait(gait, out)
    assert json.loads(out.read_text()) == obj
    again = load_gait(out)
    np.testing.assert_array_equal(again.coefficients, gait.coefficients)


def test_path_and_derivatives_match_numpy_polyval(rng):
    gait = gait_from_dict(_valid())
    for s in rng.uniform(0.0, 1.0, 5):
        q, dq, ddq = gait.path(float(s))
        for k, row in enumerate(gait.coefficients):
            assert q[k] == pytest.approx(np.polyval(row, s), abs=1e-15)
            assert dq[k] == pytest.approx(np.polyval(np.polyder(row), s), abs=1e-14)
            assert ddq[k] == pytest.approx(np.polyval(np.polyder(row, 2), s), abs=1e-14)
    s = rng.uniform(0.0, 1.0, 7)
    grid = gait.path_grid(s)
    for i, si in enumerate(s):
        for a, b in zip(grid, gait.path(float(si)), strict=True):
            np.testing.assert_allclose(a[i], b, atol=1e-15)
    assert gait.zmp(0.0) == -0.02 and gait.zmp(1.0) == pytest.approx(0.12) and gait.zmp_slope == pytest.approx(0.14)


@pytest.mark.parametrize("where, key", [
    ((), "speed"),
    (("joint_path",), "knots"),
    (("joint_path", "coefficients"), "stance_elbow"),
    (("zmp_path",), "middle"),
])
def test_unknown_key_is_named(tmp_path, where, key):
    obj = _valid()
    node = obj
    for w in where:
        node = node[w]
    node[key] = 1.0
    err = _error(tmp_path, obj)
    full = ".".join(where + (key,))
    assert err.key == full and f"unknown key '{full}'" in str(err)


@pytest.mark.parametrize("role", ["stance_knee", "swing_ankle"])
def test_missing_role_is_named(tmp_path, role):
    obj = _valid()
    del obj["joint_path"]["coefficients"][role]
    err = _error(tmp_path, obj)
    assert err.key == f"joint_path.coefficients.{role}" and "missing" in str(err)


@pytest.mark.parametrize("missing", ["format", "joint_path", "zmp_path"])
def test_missing_top_level_key_is_named(tmp_path, missing):
    obj = _valid()
    del obj[missing]
    assert _error(tmp_path, obj).key == missing


@pytest.mark.parametrize("value, index", [
    ([], None), ("0.1 0.2", None), ([0.1, "x", 0.3], 1), ([0.1, True], 1), ([0.1, None], 1), ([0.2, {"a": 1}], 1),
])
def test_empty_or_non_numeric_coefficients_are_named(tmp_path, value, index):
    obj = _valid()
    obj["joint_path"]["coefficients"]["swing_hip"] = value
    err = _error(tmp_path, obj)
    expected = "joint_path.coefficients.swing_hip" + ("" if index is None else f"[{index}]")
    assert err.key == expected


def test_non_finite_coefficient_is_named(tmp_path):
    path = tmp_path / "nan.json"
    text = json.dumps(_valid()).replace('"stance_hip": [0.1,', '"stance_hip": [NaN,')
    path.write_text(text)
    with pytest.raises(GaitError) as info:
        load_gait(path)
    assert info.value.key == "joint_path.coefficients.stance_hip[0]"


def test_an_integer_beyond_a_floats_range_is_named_not_overflowed(tmp_path):
    path = tmp_path / "huge.json"
    path.write_text(json.dumps(_valid()).replace('"stance_hip": [0.1,', '"stance_hip": [1' + "0" * 400 + ","))
    with pytest.raises(GaitError, match="finite number, got an integer of 401 digits") as info:
        load_gait(path)
    assert info.value.key == "joint_path.coefficients.stance_hip[0]"


@pytest.mark.parametrize("content, words", [
    (b'{"format": "caf\xe9"}', "not UTF-8 text (byte 0xe9 at offset 15)"),
    (b"\x89PNG\r\n\x1a\n\x00", "not UTF-8 text (byte 0x89 at offset 0)"),
    (b"[" * 100000, "nested too deeply"),
])
def test_a_file_that_is_not_json_text_is_refused_naming_it(tmp_path, content, words):
    """Bytes that are not UTF-8 (a Latin-1 file, an image) and JSON nested beyond Python's recursion
    limit: a `GaitError` naming the file, not a UnicodeDecodeError or RecursionError."""
    path = tmp_path / "bad.json"
    path.write_bytes(content)
    with pytest.raises(GaitError, match=re.escape(words)) as info:
        load_gait(path)
    assert str(path) in str(info.value)

def test_constant_joint_path_is_refused(tmp_path):
    obj = _valid()
    obj["joint_path"]["coefficients"]["stance_ankle"] = [0.3]
    assert _error(tmp_path, obj).key == "joint_path.coefficients.stance_ankle"


@pytest.mark.parametrize("end, value", [("start", -0.0601), ("end", 0.2001), ("start", 0.5), ("end", -1.0)])
def test_zmp_path_leaving_the_sole_is_named(tmp_path, end, value):
    obj = _valid()
    obj["zmp_path"][end] = value
    err = _error(tmp_path, obj)
    assert err.key == f"zmp_path.{end}" and "leaves the sole" in str(err)


def test_zmp_on_the_edges_of_the_sole_is_accepted(tmp_path):
    obj = _valid()
    obj["zmp_path"] = {"start": -0.06, "end": 0.20}
    gait = load_gait(_write(tmp_path, obj))
    assert (gait.zmp_start, gait.zmp_end) == (-0.06, 0.20)


def test_sole_extent_comes_from_the_robot_description(tmp_path):
    obj = _valid()
    obj["zmp_path"]["end"] = 0.15
    with pytest.raises(GaitError):
        load_gait(_write(tmp_path, obj), robot=RobotDescription(heel_x=-0.05, toe_x=0.10))


@pytest.mark.parametrize("mutate, key", [
    (lambda o: o.__setitem__("format", "zmp-pathfollow-gait/3"), "format"),
    (lambda o: o["joint_path"].__setitem__("basis", "chebyshev"), "joint_path.basis"),
    (lambda o: o.__setitem__("description", 3), "description"),
    (lambda o: o.__setitem__("joint_path", [1, 2]), "joint_path"),
    (lambda o: o["zmp_path"].__setitem__("start", "-0.02"), "zmp_path.start"),
])
def test_wrong_values_are_named(tmp_path, mutate, key):
    obj = copy.deepcopy(_valid())
    mutate(obj)
    assert _error(tmp_path, obj).key == key


def test_top_level_must_be_an_object(tmp_path):
    err = _error(tmp_path, [1, 2, 3])
    assert "gait file must be a JSON object" in str(err)


def test_unreadable_files_are_reported(tmp_path):
    with pytest.raises(GaitError, match="not found"):
        load_gait(tmp_path / "absent.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{\"format\": ")
    with pytest.raises(GaitError, match="not valid JSON"):
        load_gait(bad)


def test_gait_object_rejects_a_wrong_shape():
    with pytest.raises(GaitError):
        Gait(coefficients=np.zeros((5, 5)), zmp_start=0.0, zmp_end=0.1)


def test_shipped_default_gait_loads():
    gait = load_gait(DEFAULT_GAIT)
    assert gait.source == str(DEFAULT_GAIT)
    assert gait.degree >= 3 and gait.description


def test_a_key_given_twice_is_refused_naming_it(tmp_path):
    text = DEFAULT_GAIT.read_text().replace('"zmp_path": {', '"zmp_path": {"start": 0.5, ', 1)
    path = tmp_path / "twice.json"
    path.write_text(text)
    with pytest.raises(GaitError, match="key 'start' appears twice") as info:
        load_gait(path)
    assert info.value.key == "start" and str(path) in str(info.value)


# -- version 2: the foot-rotation phase ---------------------------------------------------------------
def _rotation(start: float = 0.8, coefficients: list | None = None) -> dict:
    obj = _valid()
    obj["format"] = FORMAT_V2
    obj["zmp_path"] = {"start": -0.02}
    obj["foot_rotation"] = {"start": start, "coefficients": [1.5, 0.4] if coefficients is None else coefficients}
    return obj


def test_a_version_2_gait_with_rotation_runs_the_zmp_to_the_toe_and_turns_the_foot_after_s_r(tmp_path):
    robot = RobotDescription()
    gait = load_gait(_write(tmp_path, _rotation()), robot)
    assert gait.version == 2 and gait.foot_rotation == FootRotation(0.8, (1.5, 0.4))
    assert gait.zmp_end == robot.toe_x  # l_d reaches the toe at s_r and stays there
    s = np.array([0.0, 0.4, 0.8, 0.9, 1.0])
    np.testing.assert_allclose(gait.zmp(s), [-0.02, -0.02 + 0.5 * (robot.toe_x + 0.02), robot.toe_x, robot.toe_x,
                                             robot.toe_x], rtol=0, atol=1e-15)
    theta, dtheta, ddtheta = gait.foot_rotation.pitch(s)
    sigma = np.maximum(s - 0.8, 0.0)
    np.testing.assert_allclose(theta, 1.5 * sigma ** 3 + 0.4 * sigma ** 2, rtol=0, atol=1e-15)
    np.testing.assert_allclose(dtheta, 4.5 * sigma ** 2 + 0.8 * sigma, rtol=0, atol=1e-15)
    np.testing.assert_allclose(ddtheta, np.where(s >= 0.8, 9.0 * sigma + 0.8, 0.0), rtol=0, atol=1e-15)


def test_version_2_round_trips_and_version_1_files_stay_version_1(tmp_path):
    rotation = load_gait(_write(tmp_path, _rotation(), "r.json"))
    save_gait(rotation, tmp_path / "r2.json")
    written = json.loads((tmp_path / "r2.json").read_text())
    assert written["format"] == FORMAT_V2 and written["zmp_path"] == {"start": -0.02}
    assert written["foot_rotation"] == {"start": 0.8, "coefficients": [1.5, 0.4]}
    again = load_gait(tmp_path / "r2.json")
    np.testing.assert_array_equal(again.coefficients, rotation.coefficients)
    assert (again.foot_rotation, again.zmp_start, again.zmp_end, again.version) == (
        rotation.foot_rotation, rotation.zmp_start, rotation.zmp_end, 2)
    flat2 = _valid()
    flat2["format"] = FORMAT_V2  # a version-2 file without rotation is a flat-foot gait
    gait = load_gait(_write(tmp_path, flat2, "f2.json"))
    assert gait.foot_rotation is None and gait.version == 2 and gait.zmp_end == 0.12
    save_gait(load_gait(DEFAULT_GAIT), tmp_path / "v1.json")
    assert json.loads((tmp_path / "v1.json").read_text())["format"] == FORMAT
    assert json.loads((tmp_path / "v1.json").read_text()) == json.loads(DEFAULT_GAIT.read_text())


@pytest.mark.parametrize("mutate, key, words", [
    (lambda o: o["foot_rotation"].__setitem__("start", 1.0), "foot_rotation.start", "must lie in (0, 1)"),
    (lambda o: o["foot_rotation"].__setitem__("start", 0.0), "foot_rotation.start", "must lie in (0, 1)"),
    (lambda o: o["foot_rotation"].__setitem__("coefficients", []), "foot_rotation.coefficients", "non-empty"),
    (lambda o: o["foot_rotation"].__setitem__("coefficients", [1.0, "x"]), "foot_rotation.coefficients[1]",
     "finite number"),
    (lambda o: o["foot_rotation"].pop("coefficients"), "foot_rotation.coefficients", "missing key"),
    (lambda o: o["zmp_path"].__setitem__("end", 0.1), "zmp_path.end", "unknown key"),
    (lambda o: o.__setitem__("format", FORMAT), "foot_rotation", "unknown key"),
])
def test_a_bad_rotation_is_named_by_its_key(tmp_path, mutate, key, words):
    obj = _rotation()
    mutate(obj)
    error = _error(tmp_path, obj)
    assert error.key == key and words in str(error) and str(tmp_path) in str(error)


def test_the_time_tracking_baseline_refuses_a_rotation_gait_naming_it(tmp_path):
    """The baseline's clock is the flat-foot orbit's: a rotation gait is refused with its key."""
    from zmp_pathfollow import Biped
    from zmp_pathfollow.controller import TimeTracking
    from zmp_pathfollow.simulate import Run
    gait = load_gait(_write(tmp_path, _rotation()))
    with pytest.raises(GaitError, match="foot-rotation phase from s = 0.8, which the time-tracking baseline does not"):
        Run.create(Biped(), TimeTracking(Biped(), gait, 1.0))
