"""experiments.leg_contacts: the first leg contact replayed from a log, in the heading frame,
and the command line's errors."""

import math
import types

import mujoco
import numpy as np
import pytest

from experiments import leg_contacts
from kangaroo_mjx.envs.contacts import ContactSensor
from kangaroo_mjx.robot import RobotInfo, load_model, mjx


def _crossed_qpos(m, yaw):
    """The keyframe turned by ``yaw`` about z, with both hips rolled inward by 0.3 rad (the
    shanks cross), and the plain keyframe so turned."""
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    d.qpos[3:7] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    plain = d.qpos.copy()
    for side, sgn in (("left", -1.0), ("right", 1.0)):
        d.qpos[m.joint(f"leg_{side}_hip_roll").qposadr[0]] = sgn * 0.3
    return plain, d.qpos.copy()


def test_first_contact_names_the_geoms_and_gives_the_feet_in_the_heading_frame():
    m = load_model()
    sensor = ContactSensor(mjx.put_model(m), RobotInfo.from_model(m))
    yaw = 0.6
    plain, crossed = _crossed_qpos(m, yaw)
    d = mujoco.MjData(m)
    d.qpos[:] = crossed
    mujoco.mj_forward(m, d)
    sole = [m.site("leg_left_sole").id, m.site("leg_right_sole").id]
    # the symmetric roll puts the soles at +-y0 of the base, swapped: left at -y0
    y0 = abs(float((d.site_xpos[sole[0]] - d.qpos[:3]) @ [-math.sin(yaw), math.cos(yaw), 0]))
    c, s = math.cos(yaw), math.sin(yaw)
    step_H = np.array([0.25, 0.2])  # footstep 1 ahead and to the left of the right foot
    p_right = d.site_xpos[sole[1], :2]
    lg = types.SimpleNamespace(
        self_collision=np.array([False, False, True, True]),
        qpos=np.stack([plain, plain, crossed, crossed]),
        swing_left=np.ones(4, bool), in_ss=np.ones(4, bool),
        footstep_W=np.tile(p_right + np.array([[c, -s], [s, c]]) @ step_H, (4, 1)),
        theta_rad=np.full(4, math.radians(30.0)), t_s=np.array([3.00, 3.01, 3.02, 3.03]),
        wbc_ok=np.array([False, True, False, False]))
    rec = leg_contacts.first_contact(m, sensor, lg, np.array([200.0, 90.0, 2.9]), sole)
    assert ["leg_left_shank_col", "leg_right_shank_col"] in rec["geoms"]
    assert rec["dt_s"] == pytest.approx(0.12)
    # the left (swing) sole 2 y0 to the right of the stance sole: -2 y0 toward its own side
    np.testing.assert_allclose(rec["swing_sole_m"][:2], [0.0, -2 * y0], atol=2e-3)
    np.testing.assert_allclose(rec["footstep_m"], step_H, atol=2e-3)
    assert rec["theta_deg"] == pytest.approx(30.0)
    assert rec["wbc_failed"] == 2  # samples 0 and 2, up to the flag's first sample (2)
    lg.self_collision[:] = False
    assert leg_contacts.first_contact(m, sensor, lg, np.array([200.0, 90.0, 2.9]), sole) is None


def test_push_rows_cover_every_combination():
    rows = leg_contacts.push_rows([150.0, 250.0], 4, [3.05, 3.35])
    assert rows.shape == (16, 3)
    assert sorted(set(rows[:, 1])) == [0.0, 90.0, 180.0, 270.0]
    assert len({tuple(r) for r in rows}) == 16


@pytest.mark.parametrize("argv, msg", [
    (["--rule", "w_theta=0.1"], "--rule"),
    (["--controller", "swing_cross_apex_m=high"], "not a number"),
    (["--method", "baseline", "--rule", "margin_m=0.01"], "only with --method rule"),
    (["--method", "no/such/folder"], "--method"),
    (["--directions", "0"], "--directions"),
    (["--method", "assets/policies/capture-region-bc", "--controller", "swing_apex_m=0.1"],
     "baseline and rule only"),
    (["--method", "assets/policies/capture-region-bc", "--wbc", "qp_max_iter=80"],
     "baseline and rule only"),
    (["--wbc", "qp_max_iter=0"], "qp_max_iter"),
    (["--wbc", "no_such_field=1"], "--wbc: expected KEY=VALUE")])
def test_bad_arguments_are_refused(argv, msg, capsys):
    with pytest.raises(SystemExit):
        leg_contacts.main(argv)
    assert msg in capsys.readouterr().err
