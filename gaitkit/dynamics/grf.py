"""Ground reaction: the resultant at the ZMP and its split between the supporting points.

Xiang et al. (2009), Section 4.2.2, Eqs. (21)-(24).

The resultant ground reaction is the wrench ``W`` the ground must supply (``gaitkit.dynamics.zmp``),
applied at the ZMP (Eq. 21: GRF = minus the active resultant). In single support it goes to
the stance foot. In double support it is split linearly between two supporting points, A on
the rear foot and B on the front foot (Eqs. 22-24)::

    d1 = |p_zmp - p_A|,  d2 = |p_zmp - p_B|,
    W_A = d2 / (d1 + d2) W,   W_B = d1 / (d1 + d2) W.

Eqs. (23)-(24) only change the reference point of each part; as a wrench (force plus moment
about the world origin) each part is its weight times ``W``, so the parts always add up to
``W`` and only the joint each part loads matters for the torques. ``transport_wrench`` gives
the moment about any point (e.g. about A or B, as printed in Eqs. 23-24).

Support modes
-------------
A *mode* names the supporting points, each a contact frame of the model:

* one point, ``"heel_l"`` or ``("heel_l",)``: single support, all of ``W`` on that frame's
  parent joint;
* two points, ``(A, B)``, e.g. ``("toe_r", "heel_l")``: the linear split, A first. Both points
  may sit on one foot (e.g. the paper's Table II single-support modes, heel + ball): if they
  share a parent joint the torques equal those of one-point single support.

Entries are frame names (looked up in ``contacts`` if given, else in the model) or frame ids.
Results always have two rows (A, B); for a one-point mode the second row is zero, its weight
0 and its joint id -1, so shapes do not change between time nodes.

Distances are 3-D Euclidean (the paper's d1, d2); with the contact points on the ground this
equals the horizontal distance. The ZMP is not required to lie between A and B (the weights
are always in [0, 1]); keeping it in the support polygon is the optimiser's constraint.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import pinocchio as pin

__all__ = [
    "FootLines",
    "contact_point",
    "foot_split",
    "distribute_grf",
    "resolve_support",
    "split_weights",
    "split_wrench",
    "transport_wrench",
]

#: Below this distance (m) from a supporting point the ZMP is taken to sit on it; the distance
#: is then not differentiable and its gradient is taken as zero.
_D_TINY = 1e-12


def resolve_support(model: pin.Model, mode, contacts: Mapping[str, int] | None = None) -> tuple[int, ...]:
    """Frame ids of the supporting points of ``mode``.

    Parameters
    ----------
    mode : str | int | sequence of one or two str/int. One point: single support; two points:
        (A rear, B front) for the linear split.
    contacts : optional mapping from contact name to frame id; names missing from it (or all
        names, if None) are looked up with ``model.getFrameId``.

    Returns
    -------
    tuple of 1 or 2 frame ids.
    """
    points = (mode,) if isinstance(mode, (str, int, np.integer)) else tuple(mode)
    if len(points) not in (1, 2):
        raise ValueError(
            f"mode must name one supporting point (single support) or two (A rear, B front), got {mode!r}"
        )
    ids = []
    for point in points:
        if isinstance(point, str):
            if contacts is not None and point in contacts:
                frame_id = int(contacts[point])
            elif model.existFrame(point):
                frame_id = model.getFrameId(point)
            else:
                raise ValueError(f"mode names contact {point!r}, which is neither in contacts nor a frame of the model")
        elif isinstance(point, (int, np.integer)):
            frame_id = int(point)
        else:
            raise ValueError(f"mode entries must be frame names or frame ids, got {point!r}")
        if not 0 <= frame_id < model.nframes:
            raise ValueError(f"mode entry {point!r} is frame id {frame_id}, outside 0..{model.nframes - 1}")
        if model.frames[frame_id].parentJoint == 0:
            raise ValueError(f"mode entry {point!r} is a frame fixed to the world, not a contact on a body")
        ids.append(frame_id)
    if len(ids) == 2 and ids[0] == ids[1]:
        raise ValueError(f"mode {mode!r} names the same supporting point twice")
    return tuple(ids)


def contact_point(model: pin.Model, data: pin.Data, frame_id: int) -> tuple[int, np.ndarray]:
    """Parent joint and world position (m, (3,)) of a contact frame; needs ``data.oMi`` at q."""
    frame = model.frames[frame_id]
    joint_id = frame.parentJoint
    return joint_id, data.oMi[joint_id].act(frame.placement.translation)


def transport_wrench(wrench: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Same wrench with its moment taken about ``point`` instead of the world origin.

    Parameters
    ----------
    wrench : (6,) ``[F; M_o]``, world axes; point : (3,) m.

    Returns
    -------
    (6,) ``[F; M_o - point × F]``, as in Eqs. (23)-(24).
    """
    f = wrench[0:3]
    out = np.array(wrench, dtype=float)
    out[3:6] -= np.array(
        (point[1] * f[2] - point[2] * f[1], point[2] * f[0] - point[0] * f[2], point[0] * f[1] - point[1] * f[0])
    )
    return out


def split_weights(
    p_zmp: np.ndarray,
    p_a: np.ndarray,
    p_b: np.ndarray,
    *,
    dzmp: np.ndarray | None = None,
    dp_a: np.ndarray | None = None,
    dp_b: np.ndarray | None = None,
):
    """Linear double-support weights of Eq. (22) and their derivatives.

    Parameters
    ----------
    p_zmp, p_a, p_b : (3,) ZMP and supporting points A, B (world, m).
    dzmp, dp_a, dp_b : optional (3, n) derivatives with respect to n variables (all or none).

    Returns
    -------
    weights : (2,) ``(d2, d1) / (d1 + d2)``, summing to 1.
    dweights : (2, n) or None; its two rows are opposite.
    """
    ra = p_zmp - p_a
    rb = p_zmp - p_b
    d1 = float(np.sqrt(ra @ ra))
    d2 = float(np.sqrt(rb @ rb))
    s = d1 + d2
    if s < _D_TINY:
        raise ValueError("double support split undefined: points A and B both coincide with the ZMP")
    weights = np.array((d2 / s, d1 / s))
    if dzmp is None:
        return weights, None
    dd1 = (ra / d1) @ (dzmp - dp_a) if d1 > _D_TINY else np.zeros(dzmp.shape[1])
    dd2 = (rb / d2) @ (dzmp - dp_b) if d2 > _D_TINY else np.zeros(dzmp.shape[1])
    dwa = (d1 * dd2 - d2 * dd1) / (s * s)
    return weights, np.stack((dwa, -dwa))


def split_wrench(
    wrench: np.ndarray,
    p_zmp: np.ndarray,
    p_a: np.ndarray,
    p_b: np.ndarray | None,
    *,
    dwrench: np.ndarray | None = None,
    dzmp: np.ndarray | None = None,
    dp_a: np.ndarray | None = None,
    dp_b: np.ndarray | None = None,
):
    """Per-point ground wrenches, Eqs. (21)-(24); ``p_b=None`` is single support.

    Parameters
    ----------
    wrench : (6,) resultant ground wrench ``W`` (world axes, about the origin, N and N·m).
    p_zmp : (3,) ZMP; p_a, p_b : (3,) supporting points (m), ``p_b`` None in single support.
    dwrench : optional (6, n); dzmp, dp_a, dp_b : optional (3, n) derivatives.

    Returns
    -------
    grf : (2, 6) wrenches on A and B, world axes about the world origin (``pin.Force``
        compatible), ``grf.sum(0) == W``. Single support: row 1 is zero.
    weights : (2,) their weights (single support: (1, 0)).
    dgrf : (2, 6, n) or None.
    dweights : (2, n) or None.
    """
    if p_b is None:
        weights = np.array((1.0, 0.0))
        dweights = None if dwrench is None else np.zeros((2, dwrench.shape[1]))
    else:
        weights, dweights = split_weights(p_zmp, p_a, p_b, dzmp=dzmp, dp_a=dp_a, dp_b=dp_b)
    grf = weights[:, None] * wrench[None, :]
    if dwrench is None:
        return grf, weights, None, None
    dgrf = weights[:, None, None] * dwrench[None] + wrench[None, :, None] * dweights[:, None, :]
    return grf, weights, dgrf, dweights


def distribute_grf(
    model: pin.Model,
    data: pin.Data,
    wrench: np.ndarray,
    p_zmp: np.ndarray,
    frame_ids: tuple[int, ...],
):
    """Ground wrench on each supporting point of a mode, Eqs. (21)-(24).

    Parameters
    ----------
    wrench : (6,) resultant ground wrench (``gaitkit.dynamics.zmp.active_resultant``).
    p_zmp : (3,) ZMP (``gaitkit.dynamics.zmp.zmp_from_wrench``).
    frame_ids : 1 or 2 contact frame ids (``resolve_support``). Needs ``data.oMi`` at q.

    Returns
    -------
    grf : (2, 6) world wrenches about the origin; weights : (2,); joint_ids : (2,) int, the
    parent joint each row acts on (-1 for the empty row of single support).
    """
    joint_a, p_a = contact_point(model, data, frame_ids[0])
    if len(frame_ids) == 1:
        joint_b, p_b = -1, None
    else:
        joint_b, p_b = contact_point(model, data, frame_ids[1])
    grf, weights, _, _ = split_wrench(np.asarray(wrench, dtype=float), p_zmp, p_a, p_b)
    return grf, weights, np.array((joint_a, joint_b))


# --------------------------------------------------------------------------- per-foot split
class FootLines:
    """The two contact lines of a double-support mode, for :func:`foot_split`.

    Parameters
    ----------
    rear, front : (2,) or (3,) ground points (m) where the rear foot (A) and the front foot (B)
        touch, e.g. the right toe and the left heel at left heel strike.  Each stands for a line
        across its foot (the foot width), so the foot's centre of pressure lies on
        ``x = rear[0]`` (resp. ``front[0]``) at a lateral offset from the point.
    smoothing : N, the scale ``epsilon`` of the smooth floor of the vertical force used only in
        the share of the horizontal force, ``Fz_s = (Fz + sqrt(Fz^2 + epsilon^2)) / 2`` (> 0 for
        every Fz, so the split is defined at every state).
    """

    __slots__ = ("rear", "front", "smoothing")

    def __init__(self, rear, front, smoothing: float):
        self.rear = np.asarray(rear, float)[:2].copy()
        self.front = np.asarray(front, float)[:2].copy()
        if not self.front[0] - self.rear[0] > 0:
            raise ValueError(f"foot lines: the front contact ({self.front[0]:.3f} m) must lie ahead of the rear "
                             f"one ({self.rear[0]:.3f} m) along x")
        if not smoothing > 0:
            raise ValueError(f"smoothing must be positive, got {smoothing!r}")
        self.smoothing = float(smoothing)

    def load_rows(self) -> np.ndarray:
        """(3, 6) rows of the linear maps ``W -> (Fz_A, Fz_B, D)`` of :func:`foot_split`: the
        rear and front vertical loads and the lateral moment about the two lines."""
        (ax, ay), (bx, by) = self.rear, self.front
        dx = bx - ax
        fz_b = np.array((0.0, 0.0, -ax / dx, 0.0, -1.0 / dx, 0.0))
        lat = np.array((0.0, 0.0, -ay, 1.0, 0.0, 0.0)) - (by - ay) * fz_b
        return np.stack((np.eye(6)[2] - fz_b, fz_b, lat))


def foot_split(wrench: np.ndarray, lines: FootLines, *, jacobian: bool = False):
    """Ground wrench of each foot in double support, each foot pushing from under itself.

    The paper's split (Eqs. 22-24, :func:`split_wrench`) gives both feet a share of the
    resultant acting at the ZMP, which lies between the feet: neither foot's centre of pressure
    (COP) is under that foot.  Here each foot's COP lies on its own contact line:

    * vertical forces from the sagittal moment balance (linear in ``W``, no division by the
      vertical force): ``Fz_B = (N_x - a_x Fz) / (b_x - a_x)``, ``Fz_A = Fz - Fz_B``, with
      ``N = (-M_y, M_x)`` the "ZMP times Fz" moment about the origin;
    * the lateral moment left over about the two lines, ``D = N_y - a_y Fz - (b_y - a_y) Fz_B``
      (``D = Fz * delta``, delta the common lateral offset of the COPs from the points), and
      the horizontal force and vertical moment are shared in the ratio
      ``rho = Fz_B / Fz_s`` of the vertical loads.

    The two wrenches add up to ``W`` exactly whatever the state; the feet push
    (``Fz_A, Fz_B >= 0``) exactly when the ZMP lies between the lines, and both COPs are on their
    soles when ``|D| <= (w / 2) Fz``: :mod:`gaitkit.walking.problem` imposes both, on the
    rows of :meth:`FootLines.load_rows`.

    Parameters
    ----------
    wrench : (6,) resultant ground wrench ``W = [F; M]``, world axes about the origin.
    lines : the contact lines of the mode.
    jacobian : also return ``d grf / d W``.

    Returns
    -------
    grf : (2, 6) wrenches on the rear (A) and front (B) foot, world axes about the origin.
    parts : dict with ``fz`` (2,) the vertical loads (A, B) and ``lateral_moment`` D (N m).
    dgrf_dw : (2, 6, 6) or None.
    """
    w = np.asarray(wrench, float)
    ax, ay = lines.rear
    bx, by = lines.front
    eps = lines.smoothing
    fx, fy, fz, mx, my, mz = w
    fz_b = (-my - ax * fz) / (bx - ax)  # = load_rows()[1] @ w
    lat = mx - ay * fz - (by - ay) * fz_b  # = load_rows()[2] @ w
    root = math.sqrt(fz * fz + eps * eps)
    fz_s = 0.5 * (fz + root)
    rho = fz_b / fz_s
    wb = np.array((rho * fx, rho * fy, fz_b, by * fz_b + rho * lat, -bx * fz_b, rho * mz))
    grf = np.stack((w - wb, wb))
    parts = {"fz": np.array((fz - fz_b, fz_b)), "lateral_moment": float(lat)}
    if not jacobian:
        return grf, parts, None
    # d/dW of fz_b, lat, fz_s, rho (rows over [fx, fy, fz, mx, my, mz])
    _, d_fzb, d_lat = lines.load_rows()
    d_fzs = np.array((0.0, 0.0, 0.5 * (1.0 + fz / root), 0.0, 0.0, 0.0))
    d_rho = (d_fzb - rho * d_fzs) / fz_s
    dwb = np.empty((6, 6))
    dwb[0] = rho * np.eye(6)[0] + fx * d_rho
    dwb[1] = rho * np.eye(6)[1] + fy * d_rho
    dwb[2] = d_fzb
    dwb[3] = by * d_fzb + rho * d_lat + lat * d_rho
    dwb[4] = -bx * d_fzb
    dwb[5] = rho * np.eye(6)[5] + mz * d_rho
    return grf, parts, np.stack((np.eye(6) - dwb, dwb))
