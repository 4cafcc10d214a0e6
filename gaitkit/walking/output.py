"""Sample a solved step on a uniform output grid (the arrays of ``trajectory.npz``)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from gaitkit.model.dofs import DOF_NAMES
from gaitkit.dynamics.two_step import two_step
from .problem import WalkingProblem


def v_names(model: pin.Model) -> list[str]:
    """Names of Pinocchio's v entries: the free-flyer's six, then the joint names."""
    names = ["root_vx", "root_vy", "root_vz", "root_wx", "root_wy", "root_wz"]
    for jid in range(2, model.njoints):
        names.append(model.names[jid])
    return names


def sample_trajectory(problem: WalkingProblem, x: np.ndarray, n_samples: int = 101) -> dict:
    """Arrays of the step on ``n_samples`` uniform times, t[0] = 0 and t[-1] = T.

    Returns a dict with ``t, q, v, a, tau, grf_left, grf_right, zmp, coordinates, control_points,
    dof_names, v_names`` (shapes in :mod:`gaitkit.outputs.results`).  ``tau`` are the real torques of the
    two-step algorithm (root components ~ 0), the net joint moments; ``tau_passive`` their passive
    part (zero without a passive-moment model), so ``tau - tau_passive`` is the active, muscular
    part; ``grf_*`` the per-foot ground wrench in world axes about the origin.
    """
    if n_samples < 2:
        raise ValueError(f"n_samples must be at least 2, got {n_samples!r}")
    model = problem.model
    T = problem.gait_params.duration
    t = np.linspace(0.0, T, n_samples)
    B0, B1, B2 = problem.basis.matrices(t)
    P = problem.control_points(x)
    c, cd, cdd = B0 @ P, B1 @ P, B2 @ P
    q, v, a = problem.cmap.to_pinocchio(c, cd, cdd)
    tau = np.zeros((n_samples, model.nv))
    tau_passive = np.zeros((n_samples, model.nv))
    grf = {"l": np.zeros((n_samples, 6)), "r": np.zeros((n_samples, 6))}
    zmp = np.zeros((n_samples, 3))
    for k in range(n_samples):
        mode = problem.dynamics_mode(t[k])
        r = two_step(model, problem.data, q[k], v[k], a[k], mode=mode.support, loads=problem.loads,
                     derivatives=False, foot_lines=problem.foot_lines_at(t[k], mode),
                     zmp_required=not problem.physical)
        tau[k], zmp[k] = r.tau, r.zmp
        tau_passive[k, problem.body_v] = problem.passive_body_torques(c[k])[0]
        for row, fid in enumerate(r.frame_ids):
            if fid < 0:
                continue
            side = model.frames[int(fid)].name[-1]
            grf[side][k] += r.grf[row]
    return {
        "t": t, "q": q, "v": v, "a": a, "tau": tau, "tau_passive": tau_passive, "grf_left": grf["l"],
        "grf_right": grf["r"], "zmp": zmp,
        "coordinates": c, "control_points": P, "dof_names": np.array(DOF_NAMES), "v_names": np.array(v_names(model)),
    }


def contact_drift(problem: WalkingProblem, x: np.ndarray, t: np.ndarray | None = None) -> dict:
    """How far the contacting foot points leave the ground (29) between the nodes.

    The contact equalities hold at the contact nodes only; between them the spline can let a
    contacting point lift or slide.  Returns the largest height ``|z|`` and speed ``|v|`` of
    the points in contact (by the gait's contact modes) on the times ``t`` (default 201 uniform
    samples over the step), with the point and time of each maximum.
    """
    model, data = problem.model, problem.kin_data
    if t is None:
        t = np.linspace(0.0, problem.gait_params.duration, 201)
    B0, B1, _ = problem.basis.matrices(np.asarray(t, float))
    P = problem.control_points(x)
    q, v, _ = problem.cmap.to_pinocchio(B0 @ P, B1 @ P, np.zeros_like(B0 @ P))
    worst = {"max_height_m": 0.0, "height_at": None, "max_speed_m_s": 0.0, "speed_at": None}
    for k, tk in enumerate(t):
        pin.forwardKinematics(model, data, q[k], v[k])
        pin.updateFramePlacements(model, data)
        for name in problem.gait.mode_at(tk).contacts:
            fid = problem.frames[name]
            z = abs(float(data.oMf[fid].translation[2]))
            speed = float(np.linalg.norm(pin.getFrameVelocity(model, data, fid, pin.LOCAL_WORLD_ALIGNED).linear))
            if z > worst["max_height_m"]:
                worst.update(max_height_m=z, height_at=[name, float(tk)])
            if speed > worst["max_speed_m_s"]:
                worst.update(max_speed_m_s=speed, speed_at=[name, float(tk)])
    return worst
