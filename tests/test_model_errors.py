"""Bad URDFs and descriptions raise the package's ModelError, naming the file and the element."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from zmp_pathfollow.description import DEFAULT_URDF, RobotDescription
from zmp_pathfollow.errors import ModelError, ZmpPathfollowError
from zmp_pathfollow.model import Biped

GOOD = DEFAULT_URDF.read_text()


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "robot.urdf"
    path.write_text(text)
    return path


def replace_once(text: str, old: str, new: str) -> str:
    assert text.count(old) >= 1, old
    return text.replace(old, new, 1)


def test_missing_urdf_file(tmp_path):
    path = tmp_path / "nope.urdf"
    with pytest.raises(ModelError, match="not found") as err:
        Biped(path)
    assert str(path) in str(err.value)


def test_unparsable_urdf(tmp_path):
    path = write(tmp_path, GOOD[: len(GOOD) // 2])
    with pytest.raises(ModelError, match="not valid XML") as err:
        Biped(path)
    assert str(path) in str(err.value) and issubclass(ModelError, ZmpPathfollowError)


def test_missing_joint(tmp_path):
    path = write(tmp_path, GOOD.replace('"right_knee"', '"right_knee_renamed"'))
    with pytest.raises(ModelError, match="joint 'right_knee' is missing") as err:
        Biped(path)
    assert err.value.element == "right_knee" and str(path) in str(err.value)


def test_missing_sole_frame(tmp_path):
    path = write(tmp_path, GOOD.replace("left_sole", "left_plate"))
    with pytest.raises(ModelError, match="sole frame 'left_sole' is missing"):
        Biped(path)


def test_sole_frame_named_by_the_description_is_used(tmp_path):
    path = write(tmp_path, GOOD.replace("left_sole", "left_plate"))
    biped = Biped(path, RobotDescription(left_sole="left_plate"))
    assert biped.model.frames[biped.sole_frame_id("left")].name == "left_plate"


def test_joint_axis_not_along_y(tmp_path):
    text = GOOD.split('<joint name="left_knee"', 1)
    text[1] = replace_once(text[1], '<axis xyz="0 1 0"/>', '<axis xyz="1 0 0"/>')
    path = write(tmp_path, '<joint name="left_knee"'.join(text))
    with pytest.raises(ModelError, match=re.escape("joint 'left_knee' axis is (1 0 0), expected (0 1 0)")):
        Biped(path)


def test_non_positive_mass(tmp_path):
    path = write(tmp_path, replace_once(GOOD, '<mass value="6.8"/>', '<mass value="-6.8"/>'))
    with pytest.raises(ModelError, match="link 'left_tibia' has mass -6.8, which is not positive"):
        Biped(path)


def test_zero_mass(tmp_path):
    path = write(tmp_path, replace_once(GOOD, '<mass value="17.0"/>', '<mass value="0"/>'))
    with pytest.raises(ModelError, match="link 'torso' has mass 0.0"):
        Biped(path)


def test_non_positive_inertia(tmp_path):
    path = write(tmp_path, replace_once(GOOD, 'iyy="0.048"', 'iyy="-0.048"'))
    with pytest.raises(ModelError, match="link 'left_femur' inertia is not positive definite"):
        Biped(path)


@pytest.mark.parametrize("old, new, message", [
    ('<mass value="6.8"/>', '<mass value="abc"/>', "mass of 'left_tibia' is 'abc', not 1 finite number"),
    ('ixx="0.048"', 'ixx="q"', "ixx of 'left_femur' is 'q'"),
    ('<origin xyz="0 0.1 0" rpy="0 0 0"/>', '<origin xyz="0 0.1 0" rpy="x 0 0"/>',
     "origin rpy of 'left_hip' is 'x 0 0'"),
    ('<origin xyz="0 0 0.3125" rpy="0 0 0"/>\n      <mass', '<origin xyz="0 0 0.3125" rpy="a b"/>\n      <mass',
     "inertial origin rpy of 'torso' is 'a b'"),
])
def test_unreadable_numbers_name_the_element_and_attribute(tmp_path, old, new, message):
    path = write(tmp_path, replace_once(GOOD, old, new))
    with pytest.raises(ModelError, match=re.escape(message)):
        Biped(path)


def test_a_model_lighter_than_its_urdf_is_refused(monkeypatch):
    """urdfdom drops an element it cannot read with only a warning; the loaded mass then differs."""
    import zmp_pathfollow.model as model

    monkeypatch.setattr(model, "urdf_total_mass", lambda path: 40.0)
    with pytest.raises(ModelError, match="Pinocchio loaded 39 kg of the URDF's 40 kg"):
        Biped()


def test_urdf_total_mass_sums_every_link():
    from zmp_pathfollow.model import urdf_total_mass

    assert urdf_total_mass(DEFAULT_URDF) == pytest.approx(39.0, rel=1e-15)
