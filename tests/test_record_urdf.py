"""URDF and frames from the MJCF: links, joints and lengths match the model MuJoCo compiles."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from fel_mj.errors import ConfigError
from fel_mj.record.urdf import URDF_VELOCITY_LIMIT, UNLIMITED_EFFORT, chain_from_mjcf, mjcf_to_urdf

import _fake_run as fr

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MODELS = [pytest.param(fr.MJCF, id="fake_twolink")]
for name in ("twolink.xml", "twolink_heavy.xml"):
    p = os.path.join(REPO, "models", name)
    if os.path.exists(p):
        MODELS.append(pytest.param(p, id=name))


@pytest.mark.parametrize("model", MODELS)
def test_urdf_structure_and_lengths(model):
    urdf = ET.fromstring(mjcf_to_urdf(model))
    assert urdf.tag == "robot"
    links = {el.get("name") for el in urdf.findall("link")}
    assert {"world", "upper_arm", "forearm", "pen"} <= links
    joints = {el.get("name"): el for el in urdf.findall("joint")}
    sh, el = joints["shoulder"], joints["elbow"]
    assert (sh.find("parent").get("link"), sh.find("child").get("link")) == ("world", "upper_arm")
    assert (el.find("parent").get("link"), el.find("child").get("link")) == ("upper_arm", "forearm")
    assert sh.find("axis").get("xyz") == "0 0 1" and el.find("axis").get("xyz") == "0 0 1"
    assert el.get("type") == "revolute"
    assert [float(el.find("limit").get(k)) for k in ("lower", "upper")] == [-2.97, 2.97]  # range in the MJCF
    assert joints["pen_fixed"].get("type") == "fixed"
    # link lengths: elbow 0.25 m from the shoulder, pen 0.22 m from the elbow (models/twolink.xml comments)
    l1 = np.linalg.norm([float(x) for x in el.find("origin").get("xyz").split()][:2])
    l2 = np.linalg.norm([float(x) for x in joints["pen_fixed"].find("origin").get("xyz").split()][:2])
    np.testing.assert_allclose([l1, l2], [0.25, 0.22], rtol=0, atol=1e-12)
    # every moving link is drawn (capsule -> cylinder + 2 spheres) and has an inertial
    for name in ("upper_arm", "forearm"):
        link = urdf.find(f"link[@name='{name}']")
        kinds = [v.find("geometry")[0].tag for v in link.findall("visual")]
        assert "cylinder" in kinds and kinds.count("sphere") >= 2
        assert float(link.find("inertial/mass").get("value")) > 0


@pytest.mark.parametrize("model", MODELS)
def test_chain_matches_mujoco_kinematics(model):
    import mujoco

    m = mujoco.MjModel.from_xml_string(model) if model.lstrip().startswith("<") else mujoco.MjModel.from_xml_path(model)
    d = mujoco.MjData(m)
    chain = chain_from_mjcf(m)
    rng = np.random.default_rng(1)
    q = rng.uniform(-2.5, 2.5, (20, 2))
    pos = chain.world_positions(q, ["shoulder", "elbow"])
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "pen")
    fore = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "forearm")
    for k in range(q.shape[0]):
        d.qpos[:2] = q[k]
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(pos["pen"][k], d.site_xpos[site], rtol=0, atol=1e-12)
        np.testing.assert_allclose(pos["forearm"][k], d.xpos[fore], rtol=0, atol=1e-12)


def test_joint_anchor_offset_is_moved_into_the_link_frame():
    xml = """<mujoco><worldbody><body name="a" pos="0.1 0 0"><joint name="j" type="hinge" axis="0 0 1" pos="0.05 0 0"/>
             <geom type="sphere" size="0.01" pos="0.2 0 0"/><site name="tip" pos="0.3 0 0"/></body></worldbody></mujoco>"""
    import mujoco

    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    d.qpos[0] = 0.7
    mujoco.mj_kinematics(m, d)
    chain = chain_from_mjcf(m)
    pos = chain.world_positions(np.array([[0.7]]), ["j"])
    np.testing.assert_allclose(pos["tip"][0], d.site_xpos[0], atol=1e-12)
    urdf = ET.fromstring(mjcf_to_urdf(m))
    assert urdf.find("joint[@name='j']/origin").get("xyz") == "0.15 0 0"


def test_bad_models(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        mjcf_to_urdf(str(tmp_path / "none.xml"))
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body><geom type='nonsense'/></body></worldbody></mujoco>")
    with pytest.raises(ConfigError, match="cannot load MJCF model"):
        mjcf_to_urdf(str(bad))
    ball = "<mujoco><worldbody><body name='b'><joint type='ball'/><geom size='0.1'/></body></worldbody></mujoco>"
    with pytest.raises(ConfigError, match="hinge and slide joints"):
        mjcf_to_urdf(ball)
    with pytest.raises(ConfigError, match="expected an MJCF path"):
        mjcf_to_urdf(3.0)


@pytest.mark.parametrize("model", MODELS)
def test_urdf_joint_limits_come_from_the_actuators(model):
    """effort = the motor's torque range (ctrlrange x gear), velocity a stated large value: never 0."""
    import mujoco

    m = mujoco.MjModel.from_xml_string(model) if model.lstrip().startswith("<") else mujoco.MjModel.from_xml_path(model)
    urdf = ET.fromstring(mjcf_to_urdf(m))
    for jname in ("shoulder", "elbow"):
        lim = urdf.find(f"joint[@name='{jname}']/limit")
        assert lim is not None, jname
        a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"{jname}_motor")
        expected = abs(m.actuator_gear[a, 0]) * np.max(np.abs(m.actuator_ctrlrange[a]))  # the MJCF's ctrlrange
        assert float(lim.get("effort")) == pytest.approx(expected, rel=1e-9) and expected > 0
        assert float(lim.get("velocity")) == URDF_VELOCITY_LIMIT > 0


def test_urdf_effort_of_gear_forcerange_and_unactuated_joints():
    xml = """<mujoco><worldbody>
      <body name="a"><joint name="geared" type="hinge" axis="0 0 1" range="-1 1"/><geom size="0.01"/>
        <body name="b" pos="0.1 0 0"><joint name="clipped" type="hinge" axis="0 0 1" range="-1 1"/><geom size="0.01"/>
          <body name="c" pos="0.1 0 0"><joint name="free_spin" type="hinge" axis="0 0 1" range="-1 1"/><geom size="0.01"/>
            <body name="d" pos="0.1 0 0"><joint name="unlimited" type="hinge" axis="0 0 1" range="-1 1"/>
              <geom size="0.01"/></body></body></body></body></worldbody>
      <actuator><motor joint="geared" gear="-20" ctrlrange="-0.5 2"/>
        <motor joint="clipped" gear="10" ctrlrange="-1 1" forcerange="-4 4"/>
        <motor joint="unlimited" ctrllimited="false"/></actuator></mujoco>"""
    urdf = ET.fromstring(mjcf_to_urdf(xml))
    effort = {j: float(urdf.find(f"joint[@name='{j}']/limit").get("effort"))
              for j in ("geared", "clipped", "free_spin", "unlimited")}
    # |gear| max|ctrlrange| = 20 * 2; min(10 * 1, 4); no actuator; no range at all
    assert effort == {"geared": 40.0, "clipped": 4.0, "free_spin": 0.0, "unlimited": UNLIMITED_EFFORT}
