"""m4jax.robot's constants describe models/m4.xml as its one loader compiles it."""

from __future__ import annotations

import mujoco
import numpy as np

from m4jax import robot


def test_constants_match_the_compiled_model():
    m = robot.spec().compile()
    names = lambda kind, ids: [mujoco.mj_id2name(m, kind, int(i)) for i in ids]  # noqa: E731
    act = mujoco.mjtObj.mjOBJ_ACTUATOR
    assert names(act, range(12)[robot.HIPS]) == list(robot.HIP_NAMES)
    assert names(act, range(12)[robot.WHEELS]) == list(robot.WHEEL_NAMES)
    assert names(act, range(12)[robot.THRUST]) == list(robot.THRUST_NAMES)
    jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in robot.HIP_NAMES]
    assert tuple(int(a) for a in m.jnt_qposadr[jid]) == robot.HIP_QPOS_ADR
    jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in robot.WHEEL_NAMES]
    assert tuple(int(a) for a in m.jnt_qposadr[jid]) == robot.WHEEL_QPOS_ADR
    wheel = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, robot.WHEEL_NAMES[0])
    assert m.geom_size[wheel, 0] == robot.WHEEL_RADIUS_M
    assert np.allclose(-m.body_pos[m.geom_bodyid[wheel], 2], robot.LEG_LENGTH_M)
    for sid, left in zip([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, n) for n in robot.ROTOR_SITES], robot.LEFT):
        assert (m.site_pos[sid, 1] == 0) and (m.body_pos[m.site_bodyid[sid], 1] > 0) == left


def test_set_terrain_resizes_the_height_field():
    s = robot.spec()
    robot.set_terrain(s, 5, 7, (0.3, 0.2, 1.0, 0.1), np.linspace(0, 1, 35).reshape(5, 7))
    m = s.compile()
    assert (m.hfield_nrow[0], m.hfield_ncol[0]) == (5, 7)
    np.testing.assert_allclose(m.hfield_size[0], [0.3, 0.2, 1.0, 0.1])
    np.testing.assert_allclose(m.hfield_data, np.linspace(0, 1, 35), atol=1e-6)
