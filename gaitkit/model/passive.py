"""Passive joint moments: the moments of the stretched passive structures (ligaments, joint
capsules, passive muscle and tendon) at the hip, knee and ankle, as functions of the joint angles.

The joint torque gaitkit's dynamics give (``tau``, the net moment of each coordinate) is then
the sum of an active, muscular part and this passive part; with a passive model the effort
(Eq. 26) and the torque limits (28) apply to the active part ``tau - tau_passive`` only.

``"riener1999"``: the double-exponential fits of Riener & Edrich (1999), Identification of
passive elastic joint moments in the lower extremities, J Biomech 32(5):539-544, measured on
relaxed subjects; each moment depends on the angles of the joints its biarticular muscles
cross (hip on hip and knee, knee on all three, ankle on knee and ankle).  Angles in degrees,
moments in N m, with gaitkit's (OpenSim's) signs -- hip and knee positive in flexion, ankle
positive in dorsiflexion, each moment positive in its coordinate's positive direction -- as the
fits are written (ankle sign flipped to dorsiflexion-positive) in the public code of Miller,
Umberger & Caldwell (2012), Limitations to maximum sprinting speed imposed by muscle mechanical
properties, J Biomech 45(6):1092-1097.  Inside gaitkit's joint limits every term is finite (the
largest exponential, the hip's at 41 deg extension, is ~94 N m), so the problem functions stay
defined at every point inside the bounds.

``"none"``: no passive moments (the paper: all of the joint torque is effort).
"""

from __future__ import annotations

import math

import numpy as np

from .dofs import DOF_NAMES

PASSIVE_MODELS = ("none", "riener1999")
#: the literature behind each model (keys of :data:`gaitkit.sources.SOURCES`)
PASSIVE_SOURCES = {"none": (), "riener1999": ("riener1999", "miller2012")}

#: Riener & Edrich (1999) fits, per moment: terms ``(sign, c0, {joint: c})`` of
#: ``sign * exp(c0 + sum_j c_j * angle_j[deg])`` plus a constant (N m).
_RIENER = {
    "hip_flexion": ([(+1, 1.4655, {"knee_angle": -0.0034, "hip_flexion": -0.0750}),
                     (-1, 1.3403, {"knee_angle": -0.0226, "hip_flexion": 0.0305})], 8.072),
    "knee_angle": ([(+1, 1.800, {"ankle_angle": 0.0460, "knee_angle": -0.0352, "hip_flexion": 0.0217}),
                    (-1, -3.971, {"ankle_angle": 0.0004, "knee_angle": 0.0495, "hip_flexion": -0.0128}),
                    (+1, 2.220, {"knee_angle": -1.50})], -4.820),
    "ankle_angle": ([(+1, -7.9763, {"ankle_angle": -0.1949, "knee_angle": 0.0008}),
                     (-1, 2.1016, {"ankle_angle": 0.0843, "knee_angle": -0.0176})], 1.792),
}

_DEG = 180.0 / math.pi


def check_passive_model(name: str) -> str:
    if name not in PASSIVE_MODELS:
        raise ValueError(f"unknown passive moment model {name!r}; choose one of {', '.join(PASSIVE_MODELS)}")
    return name


def passive_moments(c: np.ndarray, model: str = "riener1999") -> tuple[np.ndarray, np.ndarray]:
    """Passive moments ``tau_p`` (55,) in coordinate order (N m, zero for the DOFs the model does
    not cover) at the coordinates ``c`` (55,) (radians for the rotations), and their Jacobian
    ``d tau_p / d c`` (55, 55)."""
    check_passive_model(model)
    c = np.asarray(c, dtype=float)
    tau = np.zeros(len(DOF_NAMES))
    jac = np.zeros((len(DOF_NAMES), len(DOF_NAMES)))
    if model == "none":
        return tau, jac
    for side in "rl":
        idx = {j: DOF_NAMES.index(f"{j}_{side}") for j in ("hip_flexion", "knee_angle", "ankle_angle")}
        deg = {j: c[i] * _DEG for j, i in idx.items()}
        for out, (terms, const) in _RIENER.items():
            row = idx[out]
            tau[row] += const
            for sign, c0, coef in terms:
                e = sign * math.exp(c0 + sum(cj * deg[j] for j, cj in coef.items()))
                tau[row] += e
                for j, cj in coef.items():
                    jac[row, idx[j]] += e * cj * _DEG
    return tau, jac


__all__ = ["PASSIVE_MODELS", "PASSIVE_SOURCES", "passive_moments", "check_passive_model"]
