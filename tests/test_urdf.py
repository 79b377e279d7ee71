"""The URDF reproduces Table I, loads in yourdfpy, and its kinematics agree with Pinocchio's."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy

from zmp_pathfollow.description import DEFAULT_URDF, SIDES

# Table I of the seed paper (lengths m, masses kg, inertias kg·m² about the CoM) and the design's seeds
# (docs/method.md).
TABLE_I = {
    "foot": (0.26, 1.0, 0.012),
    "femur": (0.4, 3.2, 0.048),
    "tibia": (0.4, 6.8, 0.069),
    "torso": (0.625, 17.0, 1.869),
}
COM = {"torso": (0, 0, 0.3125), "femur": (0, 0, -0.2), "tibia": (0, 0, -0.2), "foot": (0.07, 0, -0.04)}


@pytest.fixture(scope="module")
def fixed_model() -> pin.Model:
    return pin.buildModelFromUrdf(str(DEFAULT_URDF))


@pytest.fixture(scope="module")
def urdf() -> yourdfpy.URDF:
    return yourdfpy.URDF.load(str(DEFAULT_URDF))


def _inertia_of(model: pin.Model, link: str) -> pin.Inertia:
    frame = model.frames[model.getFrameId(link)]
    if frame.parentJoint == 0:
        return model.inertias[0]  # with a fixed base, the root link's inertia sits here (STACK_NOTES)
    return model.inertias[frame.parentJoint]


def test_urdf_reproduces_table_one_masses_inertias_and_com(fixed_model):
    for segment, (_, mass, inertia) in TABLE_I.items():
        links = ["torso"] if segment == "torso" else [f"{s}_{segment}" for s in SIDES]
        for link in links:
            body = _inertia_of(fixed_model, link)
            assert body.mass == pytest.approx(mass, rel=1e-15), link
            np.testing.assert_allclose(body.inertia, inertia * np.eye(3), rtol=1e-15, atol=0)
            np.testing.assert_allclose(body.lever, COM[segment], atol=1e-15)


def test_total_mass_is_39_kg(biped):
    assert biped.mass == pytest.approx(39.0, rel=1e-15)


def test_segment_lengths_and_foot_dimensions(fixed_model, biped):
    data = fixed_model.createData()
    pin.framesForwardKinematics(fixed_model, data, np.zeros(fixed_model.nq))
    for side in SIDES:
        pos = {n: data.oMf[fixed_model.getFrameId(n)].translation for n in
               (f"{side}_hip", f"{side}_knee", f"{side}_ankle", f"{side}_sole")}
        assert np.linalg.norm(pos[f"{side}_hip"] - pos[f"{side}_knee"]) == pytest.approx(0.4, abs=1e-15)
        assert np.linalg.norm(pos[f"{side}_knee"] - pos[f"{side}_ankle"]) == pytest.approx(0.4, abs=1e-15)
        # the sole frame is h_p = 0.08 m straight below the ankle
        np.testing.assert_allclose(pos[f"{side}_ankle"] - pos[f"{side}_sole"], [0, 0, 0.08], atol=1e-15)
        assert pos[f"{side}_hip"][1] == pytest.approx(0.1 if side == "left" else -0.1)
    desc = biped.description
    assert (desc.heel_x, desc.toe_x) == (-0.06, 0.20)
    assert desc.foot_length == pytest.approx(TABLE_I["foot"][0], abs=1e-15)


def test_visual_geometry_draws_torso_length_and_a_foot_from_heel_to_toe(urdf):
    torso = urdf.link_map["torso"].visuals[0]
    assert torso.geometry.box.size[2] == pytest.approx(TABLE_I["torso"][0])
    for side in SIDES:
        foot = urdf.link_map[f"{side}_foot"].visuals[0]
        size = foot.geometry.box.size
        centre = foot.origin[:3, 3]
        assert centre[0] - size[0] / 2 == pytest.approx(-0.06)
        assert centre[0] + size[0] / 2 == pytest.approx(0.20)
        assert centre[2] - size[2] / 2 == pytest.approx(-0.08)
    named = {m.name: m.color.rgba for m in urdf.robot.materials}
    colours = {side: named[urdf.link_map[f"{side}_femur"].visuals[0].material.name] for side in SIDES}
    assert not np.allclose(colours["left"], colours["right"])


def test_urdf_validates_in_yourdfpy(urdf):
    assert urdf.validate()
    assert set(urdf.actuated_joint_names) == {f"{s}_{j}" for s in SIDES for j in ("hip", "knee", "ankle")}


def test_yourdfpy_and_pinocchio_kinematics_agree_on_random_postures(fixed_model, urdf, rng):
    data = fixed_model.createData()
    names = [fixed_model.names[i] for i in range(1, fixed_model.njoints)]
    frames = [f.name for f in fixed_model.frames if f.type == pin.FrameType.BODY and f.name != "torso"]
    assert {"left_sole", "right_sole"} <= set(frames)
    for _ in range(10):
        cfg = rng.uniform(-1.2, 1.2, len(names))
        pin.framesForwardKinematics(fixed_model, data, cfg)
        urdf.update_cfg(dict(zip(names, cfg, strict=True)))
        for frame in frames:
            T_urdf = urdf.get_transform(frame_to=frame, frame_from="torso")
            np.testing.assert_allclose(data.oMf[fixed_model.getFrameId(frame)].homogeneous, T_urdf,
                                       atol=1e-12, err_msg=frame)


_COLLISION = ('<collision>\n      <origin xyz="0.07 0 -0.04" rpy="0 0 0"/>\n'
              '      <geometry><box size="0.26 0.09 0.08"/></geometry>')


def _feet(tmp_path, left: str, right: str | None = None):
    """The default URDF with the foot collision boxes' opening replaced (left foot first, then right)."""
    text = DEFAULT_URDF.read_text()
    assert text.count(_COLLISION) == 2
    head, mid, tail = text.split(_COLLISION)
    path = tmp_path / "feet.urdf"
    path.write_text(head + left + mid + (left if right is None else right) + tail)
    return path


def test_the_sole_extent_is_read_from_the_feet_collision_boxes(biped, tmp_path):
    """Heel and toe come from the URDF: Table I's foot gives (-0.06, 0.20); a 0.30 m box ahead gives 0.24."""
    from zmp_pathfollow.model import Biped, sole_extent
    for side in SIDES:
        assert sole_extent(DEFAULT_URDF, biped.fixed_model, f"{side}_sole") == pytest.approx((-0.06, 0.20), abs=1e-15)
    longer = _feet(tmp_path, _COLLISION.replace('xyz="0.07 0 -0.04"', 'xyz="0.09 0 -0.04"')
                   .replace('size="0.26 0.09 0.08"', 'size="0.30 0.09 0.08"'))
    desc = Biped(longer).description
    assert (desc.heel_x, desc.toe_x) == pytest.approx((-0.06, 0.24), abs=1e-15)
    # a description given by the caller is used as it is
    from zmp_pathfollow.description import RobotDescription
    assert Biped(longer, RobotDescription(toe_x=0.1)).description.toe_x == 0.1


def test_a_box_off_the_sole_plane_is_not_a_sole_and_no_box_keeps_the_defaults(tmp_path):
    from zmp_pathfollow.description import RobotDescription
    from zmp_pathfollow.model import Biped
    # 1 cm above the sole plane, and longer: were it taken for the sole, the toe would be at 0.24 m
    raised = _feet(tmp_path, _COLLISION.replace('xyz="0.07 0 -0.04"', 'xyz="0.09 0 -0.03"')
                   .replace('size="0.26 0.09 0.08"', 'size="0.30 0.09 0.08"'))
    default = RobotDescription()
    desc = Biped(raised).description
    assert (desc.heel_x, desc.toe_x) == (default.heel_x, default.toe_x)


def test_feet_of_different_lengths_are_refused_naming_both(tmp_path):
    from zmp_pathfollow.errors import ModelError
    from zmp_pathfollow.model import Biped
    path = _feet(tmp_path, _COLLISION, _COLLISION.replace('size="0.26 0.09 0.08"', 'size="0.28 0.09 0.08"'))
    with pytest.raises(ModelError, match=r"soles differ: left heel/toe \(-0.06, 0.2\), right \(-0.07, 0.21"):
        Biped(path)
