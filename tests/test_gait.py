"""Gait files `zmp-pathfollow-gait/1`: exact round trip, path derivatives, and errors naming file and key."""
from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from zmp_pathfollow.description import ROLES, RobotDescription
from zmp_pathfollow.errors import GaitError
from zmp_pathfollow.gait import DEFAULT_GAIT, FORMAT, Gait, gait_from_dict, load_gait, save_gait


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
    (lambda o: o.__setitem__("format", "zmp-pathfollow-gait/2"), "format"),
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
