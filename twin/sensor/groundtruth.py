"""Ground truth of the IMU: the pose and velocity of site `imu` (frame S) in the world R.

The rig has one hinge fixed to the world, so the site's motion is a rotation
by the joint angle q about the fixed axis through the fixed anchor:

    p_RS_R(q) = a + Rot(n, q) (p0 - a),   R_RS(q) = Rot(n, q) R0,   v_RS_R = q' n x (p - a)

with n, a, p0, R0 read from MuJoCo's kinematics at q = 0. The tests hold this
to MuJoCo's own forward kinematics at other angles.
"""

from __future__ import annotations

import mujoco
import numpy as np

from twin.rig.plant import JOINT_NAME

IMU_SITE = "imu"


def hinge_frame(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    """Axis n, anchor a, site position p0 and orientation R0 (world), and T_BS, at q = 0."""
    data = mujoco.MjData(model)
    data.qpos[:] = 0.0
    mujoco.mj_kinematics(model, data)
    j = model.joint(JOINT_NAME).id
    body = model.jnt_bodyid[j]
    site = model.site(IMU_SITE).id
    r_rb = data.xmat[body].reshape(3, 3)
    r_rs = data.site_xmat[site].reshape(3, 3).copy()
    t_bs = np.eye(4)
    t_bs[:3, :3] = r_rb.T @ r_rs
    t_bs[:3, 3] = r_rb.T @ (data.site_xpos[site] - data.xpos[body])
    return {
        "axis": data.xaxis[j].copy(),
        "anchor": data.xanchor[j].copy(),
        "p0": data.site_xpos[site].copy(),
        "R0": r_rs,
        "T_BS": t_bs,  # pose of S in the rotor body frame B
    }


def _rotations(axis: np.ndarray, angle_rad: np.ndarray) -> np.ndarray:
    """Rodrigues: (M, 3, 3) rotations by each angle about the unit axis."""
    n = axis / np.linalg.norm(axis)
    k = np.array([[0, -n[2], n[1]], [n[2], 0, -n[0]], [-n[1], n[0], 0]])
    c, s = np.cos(angle_rad)[:, None, None], np.sin(angle_rad)[:, None, None]
    return np.eye(3) + s * k + (1 - c) * (k @ k)


def quat_wxyz(r: np.ndarray) -> np.ndarray:
    """Unit quaternions (w first, w >= 0) of (M, 3, 3) rotation matrices."""
    out = np.empty((len(r), 4))
    for i, m in enumerate(r):
        mujoco.mju_mat2Quat(out[i], m.reshape(9))
    out[out[:, 0] < 0] *= -1
    return out


def hinge_quat_wxyz(frame: dict[str, np.ndarray], angle_rad: np.ndarray) -> np.ndarray:
    """q_RS (M, 4, w first, w >= 0): the rotation by q about n composed with R0's quaternion."""
    q0 = quat_wxyz(frame["R0"][None])[0]
    n = frame["axis"] / np.linalg.norm(frame["axis"])
    half = 0.5 * angle_rad
    w1, v1 = np.cos(half)[:, None], np.sin(half)[:, None] * n
    w0, v0 = q0[0], q0[1:]
    q = np.concatenate([w1 * w0 - v1 @ v0[:, None], w1 * v0 + w0 * v1 + np.cross(v1, v0)], axis=1)
    q[q[:, 0] < 0] *= -1
    return q


def imu_pose(frame: dict[str, np.ndarray], angle_rad: np.ndarray, rate_rad_s: np.ndarray) -> dict[str, np.ndarray]:
    """p_RS_R (M, 3), q_RS (M, 4, w first) and v_RS_R (M, 3) at the given joint angles and rates."""
    rot = _rotations(frame["axis"], np.asarray(angle_rad, dtype=float))
    lever = rot @ (frame["p0"] - frame["anchor"])
    p = frame["anchor"] + lever
    q = hinge_quat_wxyz(frame, np.asarray(angle_rad, dtype=float))
    omega = np.asarray(rate_rad_s, dtype=float)[:, None] * frame["axis"]
    v = np.cross(omega, lever)
    # (+ 0.0 turns the -0.0 that cross products leave into 0.0, for tidy CSVs.)
    return {"p_RS_R": p + 0.0, "q_RS": q + 0.0, "v_RS_R": v + 0.0}
