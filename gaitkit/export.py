"""Export a predicted walk: OpenSim ``.mot`` files (motion, ground reactions) or a tidy CSV.

Everything is written for a full stride by default (:func:`gaitkit.stride.build_strides`: the step
and its mirror image), into the result directory, and never over an existing file unless
``force``.  Each file is written to a temporary name and renamed, so an interrupted export
leaves no half file.

``--format mot``
----------------
``stride_coordinates.mot``
    OpenSim motion: ``time`` then the 55 coordinates under their gaitkit names, which are the
    names of the Rajagopal et al. (2016) model where it has the coordinate (``pelvis_tilt``,
    ``hip_flexion_r``, ``knee_angle_r``, ``lumbar_extension``, ``arm_flex_r`` ...) with the same
    signs (:mod:`gaitkit.dofs`); the DOFs it lacks keep gaitkit's names (``thoracolumbar_*``,
    ``midthoracic_*``, ``upperthoracic_*``, ``clavicle_*``, ``neck_*``, ``head_*``).  Rotations in
    degrees (header ``inDegrees=yes``), ``pelvis_tx, _ty, _tz`` in metres.  The pelvis coordinates
    *are* OpenSim's (:mod:`gaitkit.root_chart`), so they are copied, only converted to degrees.
``stride_grf.mot``
    Ground reactions in OpenSim's external-loads layout (as in OpenSim's example data): ``time``,
    then per foot, right first, ``ground_force_<s>_vx, _vy, _vz`` (N), ``ground_force_<s>_px, _py,
    _pz`` (centre of pressure, m), ``ground_torque_<s>_x, _y, _z`` (N·m), all in OpenSim's ground
    frame.  Header ``inDegrees=no``.
``stride_grf.xml``
    The matching ``ExternalLoads`` (two ``ExternalForce``: on ``calcn_r`` / ``calcn_l``, force and
    point expressed in ground), for OpenSim's inverse dynamics or Moco.

Frames and the centre of pressure
---------------------------------
gaitkit's world is x forward, y left, z up; OpenSim's ground is X forward, Y up, Z right, so a
vector maps as ``(X, Y, Z) = (x, z, -y)`` (:data:`gaitkit.root_chart.OPENSIM_TO_WORLD`; a proper
rotation, so forces, points and torques all map the same way).  Each foot's ground wrench
``[F; n_O]`` (world axes, about the origin) is written as the force ``F`` applied at its centre of
pressure ``p`` on the ground ``z = 0``, where the horizontal moments vanish,

    p_x = -n_Oy / F_z,   p_y = n_Ox / F_z,   and the free torque  tau_z = n_Oz - (p_x F_y - p_y F_x),

plus that free (vertical) torque in the torque columns (OpenSim ``ground_torque_<s>_y``; the other
two are zero).  The written force system has the same moment about every point as gaitkit's.
A foot with ``F_z <= fz_min`` (default :data:`FZ_UNLOADED`) is unloaded: force, point and torque
are written as zeros.

gaitkit's ground reaction model (Eqs. 21-24 of Xiang et al. 2009) splits *one* resultant, applied at
the ZMP, between the feet in double support: each foot's share is a scalar multiple of it, so both
feet's centres of pressure are the ZMP, which lies between the feet, not under either one.  In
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

from .dofs import DOF_TABLE
from .stride import Stride, gait_events, stride_from_result

__all__ = [
    "FORMATS",
    "FZ_UNLOADED",
    "center_of_pressure",
    "export_result",
    "grf_table",
    "read_mot",
    "to_opensim",
    "write_csv",
    "write_external_loads_xml",
    "write_mot",
]

log = logging.getLogger(__name__)

FORMATS = ("mot", "csv")
#: A foot carrying at most this vertical force (N) is written as unloaded.
FZ_UNLOADED = 1e-3
#: Significant digits of every written number.
PRECISION = 10
COORDINATES_MOT = "stride_coordinates.mot"
GRF_MOT = "stride_grf.mot"
GRF_XML = "stride_grf.xml"
STRIDE_CSV = "stride.csv"
EVENTS_CSV = "stride_events.csv"
_SIDES = (("r", "right"), ("l", "left"))  # OpenSim's example order: right foot first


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
    fx, fy, fz, nx, ny, nz = w.T
    if np.any(fz < -fz_min):
        k = int(np.argmin(fz))
        raise ValueError(f"the ground pulls the foot (F_z = {fz[k]:.6g} N at sample {k}): no centre of pressure")
    loaded = fz > fz_min
    dropped = np.abs(w[~loaded]).max() if np.any(~loaded) else 0.0
    if dropped > fz_min:
        log.warning("an unloaded foot (F_z <= %g N) carries a wrench component of %.3g; written as zero",
                    fz_min, dropped)
    safe = np.where(loaded, fz, 1.0)
    px, py = np.where(loaded, -ny / safe, np.nan), np.where(loaded, nx / safe, np.nan)
    free = np.where(loaded, nz - (px * fy - py * fx), 0.0)
    cop = np.stack([px, py, np.where(loaded, 0.0, np.nan)], axis=1)
    return cop, free, loaded


def grf_table(stride: Stride, *, fz_min: float = FZ_UNLOADED) -> tuple[list[str], np.ndarray]:
    """Columns and values (n, 19) of the ground-reaction ``.mot`` in OpenSim's ground frame."""
    columns, blocks = ["time"], [stride.t[:, None]]
    for s, side in _SIDES:
        wrench = getattr(stride, f"grf_{side}")
        cop, free, loaded = center_of_pressure(wrench, fz_min=fz_min)
        force = np.where(loaded[:, None], to_opensim(wrench[:, :3]), 0.0)
        point = np.where(loaded[:, None], to_opensim(np.nan_to_num(cop)), 0.0)
        torque = to_opensim(np.c_[np.zeros((free.size, 2)), free])
        columns += [f"ground_force_{s}_v{a}" for a in "xyz"] + [f"ground_force_{s}_p{a}" for a in "xyz"]
        columns += [f"ground_torque_{s}_{a}" for a in "xyz"]
        blocks += [force, point, torque]
    return columns, np.concatenate(blocks, axis=1)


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


def write_external_loads_xml(path, datafile: str, *, force: bool = False) -> Path:
    """Write the OpenSim ``ExternalLoads`` for :data:`GRF_MOT` (forces on ``calcn_r``/``calcn_l``)."""
    forces = []
    for s, side in _SIDES:
        forces.append(f"""\t\t\t<ExternalForce name="{side}_grf">
\t\t\t\t<applied_to_body>calcn_{s}</applied_to_body>
\t\t\t\t<force_expressed_in_body>ground</force_expressed_in_body>
\t\t\t\t<point_expressed_in_body>ground</point_expressed_in_body>
\t\t\t\t<force_identifier>ground_force_{s}_v</force_identifier>
\t\t\t\t<point_identifier>ground_force_{s}_p</point_identifier>
\t\t\t\t<torque_identifier>ground_torque_{s}_</torque_identifier>
\t\t\t</ExternalForce>""")
    text = ('<?xml version="1.0" encoding="UTF-8" ?>\n<OpenSimDocument Version="40000">\n'
            '\t<ExternalLoads name="gaitkit_grf">\n\t\t<objects>\n' + "\n".join(forces) +
            "\n\t\t</objects>\n\t\t<groups />\n"
            f"\t\t<datafile>{datafile}</datafile>\n\t</ExternalLoads>\n</OpenSimDocument>\n")
    return _write_text(Path(path), text, force=force)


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


def write_csv(stride: Stride, path, *, fz_min: float = FZ_UNLOADED, force: bool = False) -> Path:
    """The tidy CSV ``time,quantity,name,value,unit`` (see the module docstring)."""
    times = [_fmt(t) for t in stride.t]
    lines = ["time,quantity,name,value,unit"]
    for quantity, name, values, unit in _csv_rows(stride, fz_min=fz_min):
        lines += [f"{t},{quantity},{name},{_fmt(v)},{unit}" for t, v in zip(times, values)]
    return _write_text(Path(path), "\n".join(lines) + "\n", force=force)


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


# --------------------------------------------------------------------------- entry point
def export_result(directory, fmt: str, *, force: bool = False, n_strides: int = 1,
                  fz_min: float = FZ_UNLOADED) -> list[Path]:
    """Export the result in ``directory`` as ``fmt`` (``"mot"`` or ``"csv"``) into that directory.

    Parameters
    ----------
    directory : a gaitkit result directory (``result.json`` + ``trajectory.npz``).
    fmt : ``"mot"``: :data:`COORDINATES_MOT`, :data:`GRF_MOT`, :data:`GRF_XML`; ``"csv"``:
        :data:`STRIDE_CSV`, :data:`EVENTS_CSV`.
    force : overwrite existing files (otherwise FileExistsError, before anything is written).
    n_strides : strides to write (default one: left heel strike to left heel strike).

    Returns
    -------
    The paths written.  A result that did not converge is exported (its best iterate) with a
    warning logged and ``gaitkit_converged=no`` in the ``.mot`` headers.
    """
    from .results import load_result

    if fmt not in FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; choose one of {', '.join(FORMATS)}")
    directory = Path(directory)
    result = load_result(directory)
    names = (COORDINATES_MOT, GRF_MOT, GRF_XML) if fmt == "mot" else (STRIDE_CSV, EVENTS_CSV)
    targets = [directory / n for n in names]
    existing = [p.name for p in targets if p.exists()]
    if existing and not force:
        raise FileExistsError(f"{directory} already holds {', '.join(existing)}; pass --force to overwrite")
    converged = result.success
    if not converged:
        log.warning("%s: the solve did not converge (%s); exporting its best iterate", directory,
                    result.summary.get("status", "unknown status"))
    stride = stride_from_result(result, n_strides)
    if fmt == "mot":
        extra = {"gaitkit_converged": "yes" if converged else "no", "gaitkit_strides": stride.n_strides}
        cols, values = coordinates_table(stride)
        write_mot(targets[0], cols, values, name="gaitkit_stride_coordinates", in_degrees=True, extra=extra,
                  force=True)
        cols, values = grf_table(stride, fz_min=fz_min)
        write_mot(targets[1], cols, values, name="gaitkit_stride_grf", in_degrees=False, extra=extra, force=True)
        write_external_loads_xml(targets[2], GRF_MOT, force=True)
    else:
        write_csv(stride, targets[0], fz_min=fz_min, force=True)
        _write_text(targets[1], _events_csv(stride, result.summary), force=True)
    return targets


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
