"""Export a predicted walk: an OpenSim model and files for it (motion, ground reactions, markers), or a tidy CSV.

Everything is written for a full stride by default (:func:`gaitkit.outputs.stride.build_strides`: the step
and its mirror image), into the result directory, and never over an existing file unless
``force``.  A result whose solve did not converge is exported (its best iterate) only with
``force``, and every header then says ``gaitkit_converged=no``.  Each file is written to a
temporary name and renamed, so an interrupted export leaves no half file.  The OpenSim round
trip (model, kinematics, inverse dynamics) is described in ``docs/opensim.md``.

``--format mot``
----------------
``stride_coordinates.mot``
    OpenSim motion: ``time`` then the 55 coordinates under their gaitkit names, which are the
    names of the Rajagopal et al. (2016) model where it has the coordinate (``pelvis_tilt``,
    ``hip_flexion_r``, ``knee_angle_r``, ``lumbar_extension``, ``arm_flex_r`` ...) with the same
    signs (:mod:`gaitkit.model.dofs`); the DOFs it lacks keep gaitkit's names (``thoracolumbar_*``,
    ``midthoracic_*``, ``upperthoracic_*``, ``clavicle_*``, ``neck_*``, ``head_*``).  Rotations in
    degrees (header ``inDegrees=yes``), ``pelvis_tx, _ty, _tz`` in metres.  The pelvis coordinates
    *are* OpenSim's (:mod:`gaitkit.model.root_chart`), so they are copied, only converted to degrees.
``stride_grf.mot``
    Ground reactions in OpenSim's external-loads layout (as in OpenSim's example data): ``time``,
    then per foot, right first, ``ground_force_<s>_vx, _vy, _vz`` (N), ``ground_force_<s>_px, _py,
    _pz`` (centre of pressure, m), ``ground_torque_<s>_x, _y, _z`` (N·m), all in OpenSim's ground
    frame.  Header ``inDegrees=no``.
    Then the same nine columns per foot *body*, ``<body>_force_v*``, ``<body>_force_p*``,
    ``<body>_torque_*`` for ``calcn_r, toes_r, calcn_l, toes_l``: gaitkit applies a foot's wrench
    on the body of its supporting point (heel: calcaneus; toe: toes), and the two choices differ
    in the MTP torque, so the split (:func:`foot_body_wrenches`) is what reproduces gaitkit's
    torques.  Header ``gaitkit_torque_residual``: how well it does (N m, ~1e-12).
``stride_grf.xml``
    The matching ``ExternalLoads``: four ``ExternalForce`` (on ``calcn_r, toes_r, calcn_l, toes_l``,
    force and point expressed in ground, from the per-body columns), for OpenSim's inverse
    dynamics or Moco.

``--format osim``
-----------------
``gaitkit55.osim`` (:mod:`gaitkit.outputs.osim`, the result's subject), the three ``mot`` files, and
``stride_markers.trc`` (the foot points and joint centres of :data:`TRC_MARKERS`, from
Pinocchio's kinematics, OpenSim ground frame, metres), ``stride_rajagopal.mot`` (the coordinates of
the Rajagopal 2016 model that gaitkit can fill, :data:`RAJAGOPAL_COORDINATES`) and
``stride_id_setup.xml`` (an ``InverseDynamicsTool`` setup on these files; run it from the result
directory; it writes ``stride_id.sto``).  ``--format trc`` and ``--format rajagopal`` write one
of those files alone.

``--format c3d``
----------------
``stride_markers.c3d``: the markers of the ``.trc`` as C3D (with ``ezc3d``, ``pip install "gaitkit[c3d]"``),
in gaitkit's world frame (Z up, the usual C3D laboratory convention), metres, single precision;
convergence and stride count in the ``GAITKIT`` parameter group.

Frames and the centre of pressure
---------------------------------
gaitkit's world is x forward, y left, z up; OpenSim's ground is X forward, Y up, Z right, so a
vector maps as ``(X, Y, Z) = (x, z, -y)`` (:data:`gaitkit.model.root_chart.OPENSIM_TO_WORLD`; a proper
rotation, so forces, points and torques all map the same way).  Each foot's ground wrench
``[F; n_O]`` (world axes, about the origin) is written as the force ``F`` applied at its centre of
pressure ``p`` on the ground ``z = 0``, where the horizontal moments vanish,

    p_x = -n_Oy / F_z,   p_y = n_Ox / F_z,   and the free torque  tau_z = n_Oz - (p_x F_y - p_y F_x),

plus that free (vertical) torque in the torque columns (OpenSim ``ground_torque_<s>_y``; the other
two are zero).  The written force system has the same moment about every point as gaitkit's.
A foot with ``F_z <= fz_min`` (default :data:`FZ_UNLOADED`) is unloaded: force, point and torque
are written as zeros.

The paper formulation's ground reaction model (Eqs. 21-24 of Xiang et al. 2009) splits *one*
resultant, applied at the ZMP, between the feet in double support: each foot's share is a scalar
multiple of it, so both feet's centres of pressure are the ZMP, which lies between the feet, not
under either one.  The physical formulation splits it per foot (:func:`gaitkit.dynamics.grf.foot_split`),
each foot's centre of pressure on its own contact line; ``trajectory.npz`` holds these per-foot
wrenches, the ones its torques were computed with, and they are what is written.  In
single support the stance foot's centre of pressure is the ZMP, inside its support polygon when
the dynamic balance constraint (30) holds.

``--format csv``
----------------
``stride.csv``, tidy (long) format, one row per value: ``time`` (s), ``quantity``, ``name``,
``value``, ``unit``; load it with e.g. ``pandas.read_csv`` and pivot as needed.  Quantities:
``coordinate`` and ``coordinate_rate`` (per DOF, deg and deg/s for rotations, m and m/s for
translations), ``generalized_force`` (per DOF, in coordinate order, N*m or N; the real torques,
the root's ~0), ``grf`` (``left_x`` ... ``right_z``, N), ``cop`` (``left_x`` ... ``right_z``, m;
``nan`` when unloaded), ``free_torque`` (``left``, ``right``, N*m), ``zmp`` (``x, y, z``, m).
Vectors in gaitkit's world frame (x forward, y left, z up).  ``stride_events.csv``: ``time, foot,
event, percent`` (heel strike, foot flat, heel off, toe off; % of the stride).
"""

from __future__ import annotations

import logging
import math
import os
from pathlib import Path

import numpy as np

from gaitkit.dynamics.zmp import cop_from_wrenches
from gaitkit.model.dofs import DOF_TABLE
from gaitkit.outputs.osim import OSIM_FILE
from gaitkit.outputs.stride import Stride, gait_events, stride_from_result

__all__ = [
    "FOOT_BODIES",
    "FORMATS",
    "FORMAT_FILES",
    "FZ_UNLOADED",
    "RAJAGOPAL_COORDINATES",
    "TRC_MARKERS",
    "center_of_pressure",
    "export_result",
    "external_loads_text",
    "foot_body_wrenches",
    "grf_table",
    "id_setup_text",
    "marker_positions",
    "rajagopal_table",
    "read_mot",
    "subject_of",
    "to_opensim",
    "trc_text",
    "write_c3d",
    "write_csv",
    "write_external_loads_xml",
    "write_mot",
]

log = logging.getLogger(__name__)

FORMATS = ("mot", "csv", "osim", "trc", "rajagopal", "c3d")
#: A foot carrying at most this vertical force (N) is written as unloaded, and one pulled by less
#: is taken as unloaded too: a load pinned at zero (the striking foot at heel strike, the rear foot
#: at foot flat) is solved to 1e-5 body weights, about 7 mN either side of zero at 75 kg
#: (measured: -3.5 mN at heel strike); the audit's pulling tolerance is 1e-4 BW.
FZ_UNLOADED = 0.1
#: Significant digits of every written number.
PRECISION = 10
COORDINATES_MOT = "stride_coordinates.mot"
GRF_MOT = "stride_grf.mot"
GRF_XML = "stride_grf.xml"
STRIDE_CSV = "stride.csv"
EVENTS_CSV = "stride_events.csv"
MARKERS_TRC = "stride_markers.trc"
MARKERS_C3D = "stride_markers.c3d"
RAJAGOPAL_MOT = "stride_rajagopal.mot"
ID_SETUP_XML = "stride_id_setup.xml"
#: what OpenSim's InverseDynamicsTool writes when run on :data:`ID_SETUP_XML` (not written by gaitkit)
ID_RESULT_STO = "stride_id.sto"
_SIDES = (("r", "right"), ("l", "left"))  # OpenSim's example order: right foot first
#: the bodies a foot's ground wrench can act on (heel, ball: calcaneus; toe: toes), right first
FOOT_BODIES = ("calcn_r", "toes_r", "calcn_l", "toes_l")
#: the markers of the ``.trc``: the foot points, then the joint centres (gaitkit.model.skeleton markers)
TRC_MARKERS = tuple(f"{p}_{s}" for s in "rl" for p in ("heel", "ball", "toe")) + tuple(
    f"{j}_{s}" for s in "rl" for j in ("hip", "knee", "ankle", "shoulder", "elbow", "wrist"))


# --------------------------------------------------------------------------- physics
def to_opensim(vectors) -> np.ndarray:
    """Vectors (..., 3) from gaitkit's world (x fwd, y left, z up) to OpenSim ground: ``(x, z, -y)``."""
    v = np.asarray(vectors, dtype=float)
    return np.stack([v[..., 0], v[..., 2], -v[..., 1]], axis=-1)


def center_of_pressure(wrench, *, fz_min: float = FZ_UNLOADED):
    """Centre of pressure and free torque of ground wrenches, gaitkit's world frame.

    Parameters
    ----------
    wrench : (N, 6) ``[F; n_O]``, world axes, moment about the world origin (N, N·m).
    fz_min : a wrench with ``F_z <= fz_min`` (N) is unloaded.

    Returns
    -------
    cop : (N, 3) m, on ``z = 0`` (NaN where unloaded).
    free_torque : (N,) N·m, the vertical moment about the centre of pressure (0 where unloaded).
    loaded : (N,) bool.

    Raises
    ------
    ValueError if a foot is pulled down (``F_z < -fz_min``): no centre of pressure exists.
    """
    w = np.atleast_2d(np.asarray(wrench, dtype=float))
    if w.shape[-1] != 6:
        raise ValueError(f"wrench must have shape (N, 6), got {w.shape}")
    fx, fy, fz, _, _, nz = w.T
    if np.any(fz < -fz_min):
        k = int(np.argmin(fz))
        raise ValueError(f"the ground pulls the foot (F_z = {fz[k]:.6g} N at sample {k}): no centre of pressure")
    cop, loaded = cop_from_wrenches(w, fz_min)
    dropped = np.abs(w[~loaded]).max() if np.any(~loaded) else 0.0
    if dropped > fz_min:
        log.warning("an unloaded foot (F_z <= %g N) carries a wrench component of %.3g; written as zero",
                    fz_min, dropped)
    px, py = cop[:, 0], cop[:, 1]
    free = np.where(loaded, nz - (px * fy - py * fx), 0.0)
    return cop, free, loaded


def grf_table(stride: Stride, *, fz_min: float = FZ_UNLOADED,
              body_wrenches: dict | None = None) -> tuple[list[str], np.ndarray]:
    """Columns and values of the ground-reaction ``.mot`` in OpenSim's ground frame.

    Per foot, right first, the standard ``ground_force_<s>_v*, _p*, ground_torque_<s>_*`` (19
    columns with ``time``); with ``body_wrenches`` (:func:`foot_body_wrenches`) also, per foot
    body (:data:`FOOT_BODIES`), ``<body>_force_v*, <body>_force_p*, <body>_torque_*``: the part of
    the foot's wrench that body carries, which is what :data:`GRF_XML` applies.
    """
    columns, blocks = ["time"], [stride.t[:, None]]
    parts = [(f"ground_force_{s}_v", f"ground_force_{s}_p", f"ground_torque_{s}_", getattr(stride, f"grf_{side}"))
             for s, side in _SIDES]
    if body_wrenches is not None:
        parts += [(f"{b}_force_v", f"{b}_force_p", f"{b}_torque_", body_wrenches[b]) for b in FOOT_BODIES]
    for force_id, point_id, torque_id, wrench in parts:
        cop, free, loaded = center_of_pressure(wrench, fz_min=fz_min)
        force = np.where(loaded[:, None], to_opensim(wrench[:, :3]), 0.0)
        point = np.where(loaded[:, None], to_opensim(np.nan_to_num(cop)), 0.0)
        torque = to_opensim(np.c_[np.zeros((free.size, 2)), free])
        columns += [force_id + a for a in "xyz"] + [point_id + a for a in "xyz"] + [torque_id + a for a in "xyz"]
        blocks += [force, point, torque]
    return columns, np.concatenate(blocks, axis=1)


def foot_body_wrenches(stride: Stride, model=None) -> tuple[dict, float]:
    """Which foot body (calcaneus or toes) carried each foot's ground wrench when gaitkit computed its torques.

    gaitkit applies a foot's ground wrench on the body of the supporting point (heel and ball on
    ``calcn_*``, toe on ``toes_*``; :mod:`gaitkit.walking.gait`, :func:`gaitkit.dynamics.two_step.two_step`), and
    ``trajectory.npz`` keeps only the foot's total.  The two choices differ in one generalised
    force only, the MTP joint's: on the toes the wrench ``w`` adds ``-S_mtp . w`` to it (``S_mtp`` the
    MTP axis' world motion vector, the toes' joint Jacobian column), on the calcaneus nothing.  So,
    per sample and foot, the body is the one whose choice reproduces gaitkit's MTP torque from
    Pinocchio's inverse dynamics of the stride (ties, e.g. an unloaded foot: the calcaneus).

    Parameters
    ----------
    stride : the stride (:func:`gaitkit.outputs.stride.stride_from_result`).
    model : the subject's free-flyer Pinocchio model (default the reference subject).

    Returns
    -------
    wrenches : body name -> (n, 6) ``[F; n_O]`` world axes about the origin (zeros where the body
        carries nothing); the calcaneus and toes of a foot add up to the foot's wrench.
    residual : max over samples and DOFs of ``|tau_rnea(q, v, a, these wrenches) - tau|`` (N·m or
        N): how well these loads reproduce gaitkit's torques (~1e-9 without other external loads).
    """
    import pinocchio as pin

    from gaitkit.model.pinocchio_model import create_data, load_model

    model = load_model() if model is None else model
    data = create_data(model)
    joint_of = {b: model.frames[model.getFrameId(b)].parentJoint for b in FOOT_BODIES}
    feet = {"r": stride.grf_right, "l": stride.grf_left}
    out = {b: np.zeros_like(stride.grf_right) for b in FOOT_BODIES}
    residual = 0.0
    for k in range(stride.t.size):
        q, v, a = stride.q[k], stride.v[k], stride.a[k]
        tau0 = pin.rnea(model, data, q, v, a).copy()
        pin.computeJointJacobians(model, data, q)
        tau = tau0.copy()
        for s, w in feet.items():
            calcn, toes = f"calcn_{s}", f"toes_{s}"
            J_toes = pin.getJointJacobian(model, data, joint_of[toes], pin.WORLD)
            J_calcn = pin.getJointJacobian(model, data, joint_of[calcn], pin.WORLD)
            mtp = model.joints[joint_of[toes]].idx_v
            shift = float(J_toes[:, mtp] @ w[k])
            on_toes = abs(stride.tau[k, mtp] - (tau0[mtp] - shift)) < abs(stride.tau[k, mtp] - tau0[mtp])
            body, J = (toes, J_toes) if on_toes else (calcn, J_calcn)
            out[body][k] = w[k]
            tau -= J.T @ w[k]
        residual = max(residual, float(np.abs(tau - stride.tau[k]).max()))
    return out, residual


def coordinates_table(stride: Stride) -> tuple[list[str], np.ndarray]:
    """Columns and values of the motion ``.mot``: time, then coordinates (deg / m)."""
    scale = np.array([math.degrees(1.0) if d.kind == "rotation" else 1.0 for d in DOF_TABLE])
    return ["time"] + [d.name for d in DOF_TABLE], np.c_[stride.t, stride.coordinates * scale]


# --------------------------------------------------------------------------- writers
def _fmt(x: float) -> str:
    return f"{x + 0.0:.{PRECISION}g}"  # + 0.0: no "-0"


def _mot_text(name: str, columns: list[str], values: np.ndarray, *, in_degrees: bool, extra: dict) -> str:
    lines = [name, "version=1", f"nRows={values.shape[0]}", f"nColumns={values.shape[1]}",
             f"inDegrees={'yes' if in_degrees else 'no'}"]
    lines += [f"{k}={v}" for k, v in extra.items()]
    lines += ["endheader", "\t".join(columns)]
    lines += ["\t".join(_fmt(x) for x in row) for row in values]
    return "\n".join(lines) + "\n"


def write_mot(path, columns, values, *, name: str, in_degrees: bool, extra: dict | None = None,
              force: bool = False) -> Path:
    """Write an OpenSim ``.mot`` (tab-separated, header ending in ``endheader``)."""
    values = np.asarray(values, dtype=float)
    if values.ndim != 2 or values.shape[1] != len(columns):
        raise ValueError(f"values must have shape (n, {len(columns)}), got {values.shape}")
    text = _mot_text(name, list(columns), values, in_degrees=in_degrees, extra=extra or {})
    return _write_text(Path(path), text, force=force)


def external_loads_text(datafile: str, *, header: str = "") -> str:
    """The OpenSim ``ExternalLoads`` XML for :data:`GRF_MOT`: one ``ExternalForce`` per foot body.

    Four forces, ``<body>_grf`` on ``calcn_r, toes_r, calcn_l, toes_l``, force and point expressed
    in ground, from the per-body columns of :func:`grf_table` (each foot's wrench on the body
    that carried it in gaitkit's dynamics; see :func:`foot_body_wrenches`).
    """
    forces = []
    for body in FOOT_BODIES:
        forces.append(f"""\t\t\t<ExternalForce name="{body}_grf">
\t\t\t\t<applied_to_body>{body}</applied_to_body>
\t\t\t\t<force_expressed_in_body>ground</force_expressed_in_body>
\t\t\t\t<point_expressed_in_body>ground</point_expressed_in_body>
\t\t\t\t<force_identifier>{body}_force_v</force_identifier>
\t\t\t\t<point_identifier>{body}_force_p</point_identifier>
\t\t\t\t<torque_identifier>{body}_torque_</torque_identifier>
\t\t\t</ExternalForce>""")
    comment = f"<!-- {header} -->\n" if header else ""
    return ('<?xml version="1.0" encoding="UTF-8" ?>\n' + comment + '<OpenSimDocument Version="40000">\n'
            '\t<ExternalLoads name="gaitkit_grf">\n\t\t<objects>\n' + "\n".join(forces) +
            "\n\t\t</objects>\n\t\t<groups />\n"
            f"\t\t<datafile>{datafile}</datafile>\n\t</ExternalLoads>\n</OpenSimDocument>\n")


def write_external_loads_xml(path, datafile: str, *, force: bool = False, header: str = "") -> Path:
    """Write :func:`external_loads_text` to ``path``."""
    return _write_text(Path(path), external_loads_text(datafile, header=header), force=force)


def _csv_rows(stride: Stride, *, fz_min: float):
    """The long-format rows: (time index, quantity, name, values (n,), unit)."""
    deg = math.degrees(1.0)
    for k, d in enumerate(DOF_TABLE):
        rot = d.kind == "rotation"
        yield "coordinate", d.name, stride.coordinates[:, k] * (deg if rot else 1.0), "deg" if rot else "m"
        yield ("coordinate_rate", d.name, stride.coordinate_rates[:, k] * (deg if rot else 1.0),
               "deg/s" if rot else "m/s")
        yield "generalized_force", d.name, stride.tau_coordinates[:, k], "N*m" if rot else "N"
    for _, side in _SIDES[::-1]:
        wrench = getattr(stride, f"grf_{side}")
        cop, free, _ = center_of_pressure(wrench, fz_min=fz_min)
        for i, a in enumerate("xyz"):
            yield "grf", f"{side}_{a}", wrench[:, i], "N"
        for i, a in enumerate("xyz"):
            yield "cop", f"{side}_{a}", cop[:, i], "m"
        yield "free_torque", side, free, "N*m"
    for i, a in enumerate("xyz"):
        yield "zmp", a, stride.zmp[:, i], "m"


def _csv_text(stride: Stride, *, fz_min: float) -> str:
    times = [_fmt(t) for t in stride.t]
    lines = ["time,quantity,name,value,unit"]
    for quantity, name, values, unit in _csv_rows(stride, fz_min=fz_min):
        lines += [f"{t},{quantity},{name},{_fmt(v)},{unit}" for t, v in zip(times, values)]
    return "\n".join(lines) + "\n"


def write_csv(stride: Stride, path, *, fz_min: float = FZ_UNLOADED, force: bool = False) -> Path:
    """The tidy CSV ``time,quantity,name,value,unit`` (see the module docstring)."""
    return _write_text(Path(path), _csv_text(stride, fz_min=fz_min), force=force)


def _events_csv(stride: Stride, summary: dict) -> str:
    events = gait_events(summary, n_strides=stride.n_strides)
    lines = ["time,foot,event,percent"]
    lines += [f"{_fmt(t)},{foot},{name},{_fmt(events.percent(t))}" for t, foot, name in events.rows()]
    return "\n".join(lines) + "\n"


def _write_text(path: Path, text: str, *, force: bool) -> Path:
    if path.exists() and not force:
        raise FileExistsError(f"{path} exists; pass --force to overwrite it")
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path


# --------------------------------------------------------------------------- markers (.trc)
def marker_positions(stride: Stride, model=None, names=TRC_MARKERS) -> np.ndarray:
    """World positions (n, len(names), 3) of skeleton markers along the stride (Pinocchio's kinematics)."""
    import pinocchio as pin

    from gaitkit.model.pinocchio_model import create_data, load_model

    model = load_model() if model is None else model
    data = create_data(model)
    ids = []
    for name in names:
        if not model.existFrame(name):
            raise KeyError(f"the model has no marker {name!r}")
        ids.append(model.getFrameId(name))
    out = np.empty((stride.t.size, len(names), 3))
    for k in range(stride.t.size):
        pin.framesForwardKinematics(model, data, stride.q[k])
        for i, fid in enumerate(ids):
            out[k, i] = data.oMf[fid].translation
    return out


def trc_text(t, names, positions, *, filename: str, extra: dict | None = None) -> str:
    """An OpenSim ``.trc`` (tab-separated, marker positions in OpenSim's ground frame, metres).

    ``positions`` (n, m, 3) in gaitkit's world frame; written as ``(x, z, -y)``.  ``extra``
    ``key=value`` tokens are appended to the first line, after the file name (OpenSim's
    TRCFileAdapter allows exactly the eight standard keys on lines 2-3, and keeps line 1 as the
    table's ``header`` metadata).  The rate is ``(n - 1) / (t[-1] - t[0])`` (a uniform grid).
    """
    t = np.asarray(t, dtype=float)
    n, m = t.size, len(names)
    if np.asarray(positions).shape != (n, m, 3):
        raise ValueError(f"positions must have shape ({n}, {m}, 3), got {np.shape(positions)}")
    dt = np.diff(t)
    if n < 2 or np.any(dt <= 0) or np.ptp(dt) > 1e-9 * max(1.0, dt.mean()):
        raise ValueError("a .trc needs at least two samples on a uniform, increasing time grid")
    rate = _fmt((n - 1) / (t[-1] - t[0]))
    xyz = to_opensim(np.asarray(positions, dtype=float))
    keys = ["DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units", "OrigDataRate", "OrigDataStartFrame",
            "OrigNumFrames"]
    values = [rate, rate, str(n), str(m), "m", rate, "1", str(n)]
    first = "\t".join(["PathFileType", "4", "(X/Y/Z)", filename] + [f"{k}={v}" for k, v in (extra or {}).items()])
    lines = [first, "\t".join(keys), "\t".join(values),
             "\t".join(["Frame#", "Time"] + [f"{name}\t\t" for name in names]).rstrip("\t"),
             "\t".join(["", ""] + [f"X{i}\tY{i}\tZ{i}" for i in range(1, m + 1)]), ""]
    for k in range(n):
        lines.append("\t".join([str(k + 1), _fmt(t[k])] + [_fmt(x) for x in xyz[k].reshape(-1)]))
    return "\n".join(lines) + "\n"


def require_ezc3d():
    """The ``ezc3d`` module (C3D writer), or an ImportError naming the package to install."""
    try:
        import ezc3d
    except ImportError as err:
        raise ImportError(f"the C3D export needs ezc3d (import ezc3d failed: {err}); install it with "
                          'pip install "gaitkit[c3d]"') from None
    return ezc3d


def write_c3d(path, t, names, positions, *, extra: dict | None = None, force: bool = False) -> Path:
    """Write marker trajectories as a C3D file with ``ezc3d`` (points only, no analog data).

    ``positions`` (n, m, 3) m, gaitkit's world frame (x forward, y left, z up: the usual C3D
    laboratory convention with Z up; ``POINT:X_SCREEN = +X``, ``POINT:Y_SCREEN = +Z``);
    ``POINT:UNITS = m``, ``POINT:RATE`` from the uniform grid ``t``.  ``extra`` goes into a
    ``GAITKIT`` parameter group (e.g. ``CONVERGED = yes``).  Values are single precision (C3D's
    float format): about 1e-7 m.
    """
    ezc3d = require_ezc3d()
    path = Path(path)
    if path.exists() and not force:
        raise FileExistsError(f"{path} exists; pass --force to overwrite it")
    t = np.asarray(t, dtype=float)
    positions = np.asarray(positions, dtype=float)
    n, m = t.size, len(names)
    if positions.shape != (n, m, 3):
        raise ValueError(f"positions must have shape ({n}, {m}, 3), got {positions.shape}")
    dt = np.diff(t)
    if n < 2 or np.any(dt <= 0) or np.ptp(dt) > 1e-9 * max(1.0, dt.mean()):
        raise ValueError("a .c3d needs at least two samples on a uniform, increasing time grid")
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [float((n - 1) / (t[-1] - t[0]))]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = tuple(names)
    points = np.ones((4, m, n))
    points[:3] = np.transpose(positions, (2, 1, 0))
    c3d["data"]["points"] = points
    c3d.add_parameter("POINT", "UNITS", "m")
    c3d.add_parameter("POINT", "X_SCREEN", "+X")
    c3d.add_parameter("POINT", "Y_SCREEN", "+Z")
    for key, value in (extra or {}).items():
        c3d.add_parameter("GAITKIT", str(key).upper(), str(value))
    tmp = path.with_name(path.name + ".tmp.c3d")
    c3d.write(str(tmp))
    os.replace(tmp, path)
    return path


# --------------------------------------------------------------------------- Rajagopal 2016
#: The coordinates of OpenSim's Rajagopal et al. (2016) full-body model (``Rajagopal2016.osim`` of
#: the OpenSim models repository) that the Rajagopal ``.mot`` fills, in that model's order, and how:
#: ``copy`` (gaitkit's coordinate of the same name and sign), ``knee_beta`` (the patella's
#: coordinate, which that model couples to ``knee_angle_<s>`` with slope 1: written equal to it),
#: ``lumbar`` (the trunk: the thorax's orientation relative to the pelvis through gaitkit's four
#: spine joints, as the lumbar joint's three angles) and ``shoulder`` (the humerus relative to the
#: thorax through the clavicle and shoulder joints, as the shoulder's three angles).
RAJAGOPAL_COORDINATES = (
    ("pelvis_tilt", "copy"), ("pelvis_list", "copy"), ("pelvis_rotation", "copy"),
    ("pelvis_tx", "copy"), ("pelvis_ty", "copy"), ("pelvis_tz", "copy"),
    *[item for s in "rl" for item in (
        (f"hip_flexion_{s}", "copy"), (f"hip_adduction_{s}", "copy"), (f"hip_rotation_{s}", "copy"),
        (f"knee_angle_{s}", "copy"), (f"knee_angle_{s}_beta", "knee_beta"), (f"ankle_angle_{s}", "copy"),
        (f"subtalar_angle_{s}", "copy"), (f"mtp_angle_{s}", "copy"))],
    ("lumbar_extension", "lumbar"), ("lumbar_bending", "lumbar"), ("lumbar_rotation", "lumbar"),
    *[item for s in "rl" for item in (
        (f"arm_flex_{s}", "shoulder"), (f"arm_add_{s}", "shoulder"), (f"arm_rot_{s}", "shoulder"),
        (f"elbow_flex_{s}", "copy"), (f"pro_sup_{s}", "copy"), (f"wrist_flex_{s}", "copy"),
        (f"wrist_dev_{s}", "copy"))],
)
#: gaitkit coordinates with no counterpart there (their motion is folded into ``lumbar`` / ``shoulder``
#: for the spine and clavicles; the neck and head are rigid with that model's torso).
RAJAGOPAL_DROPPED = ("thoracolumbar_", "midthoracic_", "upperthoracic_", "clavicle_", "neck_", "head_")


def _axis_rotation(axis, angle) -> np.ndarray:
    """(n, 3, 3) rotations by ``angle`` (n,) about the unit ``axis`` (Rodrigues)."""
    a = np.asarray(axis, dtype=float)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    th = np.asarray(angle, dtype=float)[:, None, None]
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * (K @ K)


def _chain_rotation(stride: Stride, dof_names) -> np.ndarray:
    """(n, 3, 3) product of the revolute rotations of ``dof_names`` (each axis in the turned frame)."""
    from gaitkit.model.dofs import DOFS

    R = np.broadcast_to(np.eye(3), (stride.t.size, 3, 3)).copy()
    for name in dof_names:
        R = R @ _axis_rotation(DOFS[name].axis, stride.coordinate(name))
    return R


def _decompose(R: np.ndarray, axes) -> np.ndarray:
    """Angles (n, 3) with ``R = R_a1(t1) R_a2(t2) R_a3(t3)`` for orthonormal axes ``a1, a2, a3``.

    In the basis ``B = [a1 a2 a3']`` (``a3' = a1 x a2``, so ``B`` is a rotation) the product is the
    body-fixed X-Y-Z sequence; ``t3`` changes sign when ``a3 = -a3'``.
    """
    a1, a2, a3 = (np.asarray(a, dtype=float) for a in axes)
    a3p = np.cross(a1, a2)
    sign = float(np.sign(a3p @ a3))
    B = np.c_[a1, a2, a3p]
    Rb = np.einsum("ji,njk,kl->nil", B, R, B)
    t2 = np.arcsin(np.clip(Rb[:, 0, 2], -1.0, 1.0))
    t1 = np.arctan2(-Rb[:, 1, 2], Rb[:, 2, 2])
    t3 = np.arctan2(-Rb[:, 0, 1], Rb[:, 0, 0])
    return np.c_[t1, t2, sign * t3]


def rajagopal_table(stride: Stride) -> tuple[list[str], np.ndarray]:
    """Columns and values (deg / m) of the ``.mot`` for the Rajagopal 2016 model (mapped coordinates only)."""
    from gaitkit.model.dofs import DOFS

    values = {}
    spine = [f"{j}_{a}" for j in ("lumbar", "thoracolumbar", "midthoracic", "upperthoracic")
             for a in ("extension", "bending", "rotation")]
    lumbar = [f"lumbar_{a}" for a in ("extension", "bending", "rotation")]
    angles = _decompose(_chain_rotation(stride, spine), [DOFS[n].axis for n in lumbar])
    values.update(zip(lumbar, angles.T))
    for s in "rl":
        arm = [f"arm_flex_{s}", f"arm_add_{s}", f"arm_rot_{s}"]
        chain = [f"clavicle_elevation_{s}", f"clavicle_protraction_{s}"] + arm
        values.update(zip(arm, _decompose(_chain_rotation(stride, chain), [DOFS[n].axis for n in arm]).T))
    columns, cols = ["time"], [stride.t]
    for name, how in RAJAGOPAL_COORDINATES:
        if how == "copy":
            value = stride.coordinate(name)
        elif how == "knee_beta":
            value = stride.coordinate(name[: -len("_beta")])
        else:
            value = values[name]
        translation = name in ("pelvis_tx", "pelvis_ty", "pelvis_tz")
        columns.append(name)
        cols.append(value if translation else np.degrees(value))
    return columns, np.column_stack(cols)


# --------------------------------------------------------------------------- inverse dynamics setup
def id_setup_text(stride: Stride, *, header: str = "") -> str:
    """An ``InverseDynamicsTool`` setup for the exported files (run it from the result directory)."""
    comment = f"<!-- {header} -->\n" if header else ""
    return ('<?xml version="1.0" encoding="UTF-8" ?>\n' + comment + '<OpenSimDocument Version="40000">\n'
            '\t<InverseDynamicsTool name="gaitkit_stride">\n'
            "\t\t<results_directory>.</results_directory>\n"
            f"\t\t<model_file>{OSIM_FILE}</model_file>\n"
            f"\t\t<time_range> {_fmt(stride.t[0])} {_fmt(stride.t[-1])}</time_range>\n"
            "\t\t<forces_to_exclude> Muscles</forces_to_exclude>\n"
            f"\t\t<external_loads_file>{GRF_XML}</external_loads_file>\n"
            f"\t\t<coordinates_file>{COORDINATES_MOT}</coordinates_file>\n"
            "\t\t<lowpass_cutoff_frequency_for_coordinates>-1</lowpass_cutoff_frequency_for_coordinates>\n"
            f"\t\t<output_gen_force_file>{ID_RESULT_STO}</output_gen_force_file>\n"
            "\t</InverseDynamicsTool>\n</OpenSimDocument>\n")


# --------------------------------------------------------------------------- entry point
#: the files each format writes, in order
FORMAT_FILES = {
    "mot": (COORDINATES_MOT, GRF_MOT, GRF_XML),
    "csv": (STRIDE_CSV, EVENTS_CSV),
    "osim": (OSIM_FILE, COORDINATES_MOT, GRF_MOT, GRF_XML, MARKERS_TRC, RAJAGOPAL_MOT, ID_SETUP_XML),
    "trc": (MARKERS_TRC,),
    "rajagopal": (RAJAGOPAL_MOT,),
    "c3d": (MARKERS_C3D,),
}


def subject_of(summary: dict) -> tuple[float, float]:
    """Stature (m) and body mass (kg) of a result (``inputs.subject``; default the reference subject)."""
    from gaitkit.model.skeleton import REFERENCE_HEIGHT, REFERENCE_MASS

    inputs = summary.get("inputs", {}) if isinstance(summary, dict) else {}
    subject = inputs.get("subject") or {}
    settings = inputs.get("settings") or {}
    height = subject.get("height", settings.get("height")) or REFERENCE_HEIGHT
    mass = subject.get("mass", settings.get("mass")) or REFERENCE_MASS
    return float(height), float(mass)


def _backpack_kg(summary: dict) -> float:
    settings = (summary.get("inputs", {}) or {}).get("settings") or {}
    return float(settings.get("backpack_kg") or 0.0)


def export_result(directory, fmt: str, *, force: bool = False, n_strides: int = 1,
                  fz_min: float = FZ_UNLOADED) -> list[Path]:
    """Export the result in ``directory`` as ``fmt`` (one of :data:`FORMATS`) into that directory.

    Parameters
    ----------
    directory : a gaitkit result directory (``result.json`` + ``trajectory.npz``).
    fmt : ``"mot"``: :data:`COORDINATES_MOT`, :data:`GRF_MOT`, :data:`GRF_XML`; ``"csv"``:
        :data:`STRIDE_CSV`, :data:`EVENTS_CSV`; ``"osim"``: the OpenSim model :data:`OSIM_FILE`
        (:mod:`gaitkit.outputs.osim`, scaled to the result's subject) with the ``mot`` files, the markers
        :data:`MARKERS_TRC`, the Rajagopal motion :data:`RAJAGOPAL_MOT` and the inverse dynamics
        setup :data:`ID_SETUP_XML`; ``"trc"``, ``"rajagopal"``, ``"c3d"``: that one file.
    force : overwrite existing files, and export a result that did not converge (its best
        iterate, marked ``gaitkit_converged=no`` in every header).  Without it either is an error
        (FileExistsError / ValueError) raised before anything is written.
    n_strides : strides to write (default one: left heel strike to left heel strike).

    Returns
    -------
    The paths written.

    Raises
    ------
    ValueError for an unknown format, a non-converged result without ``force``, a trajectory
    without ground reactions; FileExistsError; gaitkit.outputs.osim.OpenSimMissingError for ``osim``
    without OpenSim installed; ImportError for ``c3d`` without ezc3d.
    """
    from gaitkit.outputs.results import load_result

    if fmt not in FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; choose one of {', '.join(FORMATS)}")
    directory = Path(directory)
    _check_grf_columns(directory)
    result = load_result(directory)
    targets = [directory / n for n in FORMAT_FILES[fmt]]
    existing = [p.name for p in targets if p.exists()]
    if existing and not force:
        raise FileExistsError(f"{directory} already holds {', '.join(existing)}; pass --force to overwrite")
    converged = result.success
    if not converged:
        status = result.summary.get("status", "unknown status")
        if not force:
            raise ValueError(f"{directory}: the solve did not converge ({status}); pass --force to export its "
                             "best iterate (the files are then marked gaitkit_converged=no)")
        log.warning("%s: the solve did not converge (%s); exporting its best iterate", directory, status)
    if fmt == "osim":
        if _backpack_kg(result.summary) > 0:
            raise ValueError(f"{directory}: the result carries a {_backpack_kg(result.summary):g} kg backpack, which "
                             "the OpenSim model does not include; its inverse dynamics would not match gaitkit's")
        from gaitkit.outputs.osim import require_opensim

        require_opensim()  # before anything is written
    if fmt == "c3d":
        require_ezc3d()
    from gaitkit.model.pinocchio_model import load_model

    height, mass = subject_of(result.summary)
    model = load_model(height=height, mass=mass)
    stride = stride_from_result(result, n_strides)
    extra = {"gaitkit_converged": "yes" if converged else "no", "gaitkit_strides": stride.n_strides}
    note = " ".join(f"{k}={v}" for k, v in extra.items())
    texts = {}  # everything is computed before the first file is written
    for name in FORMAT_FILES[fmt]:
        if name == COORDINATES_MOT:
            cols, values = coordinates_table(stride)
            texts[name] = _mot_text("gaitkit_stride_coordinates", cols, values, in_degrees=True, extra=extra)
        elif name == GRF_MOT:
            bodies, residual = foot_body_wrenches(stride, model)
            scale = max(1.0, float(np.abs(stride.tau[:, 6:]).max()))
            if residual > 1e-6 * scale and _backpack_kg(result.summary) == 0:
                log.warning("%s: the exported ground reactions reproduce gaitkit's torques only to %.3g (N m)",
                            directory, residual)
            cols, values = grf_table(stride, fz_min=fz_min, body_wrenches=bodies)
            texts[name] = _mot_text("gaitkit_stride_grf", cols, values, in_degrees=False,
                                    extra=dict(extra, gaitkit_torque_residual=_fmt(residual)))
        elif name == GRF_XML:
            texts[name] = external_loads_text(GRF_MOT, header=f"gaitkit {note}")
        elif name == STRIDE_CSV:
            texts[name] = _csv_text(stride, fz_min=fz_min)
        elif name == EVENTS_CSV:
            texts[name] = _events_csv(stride, result.summary)
        elif name in (MARKERS_TRC, MARKERS_C3D):
            markers = marker_positions(stride, model)
            if name == MARKERS_TRC:
                texts[name] = trc_text(stride.t, TRC_MARKERS, markers, filename=MARKERS_TRC, extra=extra)
        elif name == RAJAGOPAL_MOT:
            cols, values = rajagopal_table(stride)
            texts[name] = _mot_text("gaitkit_stride_rajagopal2016", cols, values, in_degrees=True,
                                    extra=dict(extra, gaitkit_model="Rajagopal2016 (approximate: see docs/opensim.md)"))
        elif name == ID_SETUP_XML:
            texts[name] = id_setup_text(stride, header=f"gaitkit {note}")
        elif name == OSIM_FILE:
            from gaitkit.outputs.osim import build_model, osim_text
            from gaitkit.model.skeleton import build_skeleton

            model_note = (f"gaitkit55, stature {height:g} m, body mass {mass:g} kg; exported from {directory.name}: "
                          f"{note}")
            texts[name] = osim_text(build_model(build_skeleton(height, mass), note=model_note),
                                    header=f"gaitkit {note}; stature {height:g} m, body mass {mass:g} kg")
    for target in targets:
        if target.name == MARKERS_C3D:
            write_c3d(target, stride.t, TRC_MARKERS, markers,
                      extra={"converged": extra["gaitkit_converged"], "strides": stride.n_strides}, force=True)
        else:
            _write_text(target, texts[target.name], force=True)
    return targets


def _check_grf_columns(directory: Path) -> None:
    """A one-line error when ``trajectory.npz`` has no ground reaction columns."""
    path = directory / "trajectory.npz"
    if not path.is_file():
        return  # load_result names what is missing
    try:
        with np.load(path, allow_pickle=False) as npz:
            files = set(npz.files)
    except Exception:  # noqa: BLE001 - load_result reports a corrupt file
        return
    missing = [k for k in ("grf_left", "grf_right") if k not in files]
    if missing:
        raise ValueError(f"{path} has no ground reaction columns ({', '.join(missing)} missing): nothing to export "
                         "as external loads; solve again with gaitkit walk")


# --------------------------------------------------------------------------- reader
def read_mot(path) -> tuple[dict, list[str], np.ndarray]:
    """Read an OpenSim ``.mot`` / ``.sto`` file.

    Returns
    -------
    header : dict of the header's ``key=value`` lines (``nRows``, ``nColumns`` as int, the rest as
        str), ``name`` (the first line, if it is not ``key=value``) and ``text`` (other lines).
    columns : the column labels (``time`` first).
    data : (nRows, nColumns) float array.

    Raises
    ------
    ValueError if there is no ``endheader``, or the row / column counts disagree with the header.
    """
    lines = Path(path).read_text().splitlines()
    try:
        end = next(i for i, line in enumerate(lines) if line.strip().lower() == "endheader")
    except StopIteration:
        raise ValueError(f"{path}: no 'endheader' line: not an OpenSim .mot/.sto file") from None
    header: dict = {"text": []}
    for i, line in enumerate(lines[:end]):
        if "=" in line:
            key, value = line.split("=", 1)
            header[key.strip()] = value.strip()
        elif i == 0:
            header["name"] = line.strip()
        elif line.strip():
            header["text"].append(line.strip())
    for key, alias in (("nRows", "datarows"), ("nColumns", "datacolumns")):
        if alias in header and key not in header:
            header[key] = header[alias]
        if key in header:
            header[key] = int(header[key])
    body = [line for line in lines[end + 1:] if line.strip()]
    if not body:
        raise ValueError(f"{path}: no column labels after 'endheader'")
    columns = body[0].split("\t") if "\t" in body[0] else body[0].split()
    columns = [c.strip() for c in columns]
    rows = [[float(x) for x in (line.split("\t") if "\t" in line else line.split())] for line in body[1:]]
    if any(len(r) != len(columns) for r in rows):
        raise ValueError(f"{path}: a data row does not have {len(columns)} values")
    data = np.array(rows, dtype=float).reshape(len(rows), len(columns))
    if header.get("nRows", data.shape[0]) != data.shape[0]:
        raise ValueError(f"{path}: header says nRows={header['nRows']} but there are {data.shape[0]} rows")
    if header.get("nColumns", data.shape[1]) != data.shape[1]:
        raise ValueError(f"{path}: header says nColumns={header['nColumns']} but there are {data.shape[1]} columns")
    return header, columns, data
