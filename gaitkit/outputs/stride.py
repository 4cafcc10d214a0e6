"""A full stride (or several) from one predicted step, by the mirror symmetry of Eq. (33).

gaitkit predicts one step, left heel strike (t = 0) to right heel strike (t = T).  Walking is
assumed symmetric and cyclic (Xiang et al. 2009, Sections 4.1 and 5.3.2): the next step is the same
motion with the two sides swapped, i.e. reflected through the sagittal plane (world ``y -> -y``) and
advanced by one step length ``L``.  Step ``j`` (0-based) of the output is step 0 shifted by ``j L``
along the walking direction, reflected first when ``j`` is odd, and delayed by ``j T``.

Per quantity, with ``M = diag(1, -1, 1)`` (the reflection), ``e`` the unit advance of
:func:`gaitkit.model.mirror.mirror_matrix` and ``e_x`` the walking direction:

* coordinates ``c'(t + T) = S c(t) + L e`` (:func:`gaitkit.model.mirror.mirror_coordinates`); rates and
  accelerations ``S cd``, ``S cdd`` (no advance);
* generalised forces in gaitkit's coordinate order ``tau_c' = S tau_c``: the force conjugate to
  ``c' = S c + L e`` keeps the power, ``tau_c' . cd' = tau_c . cd``, and ``S`` is orthogonal.  The
  body rows of ``tau`` (Pinocchio's v order) are permuted into coordinate order with
  :attr:`gaitkit.model.coordinates.CoordinateMap.idx_v`; the free-flyer rows (about zero after the GRF is
  applied) become the forces conjugate to the six pelvis coordinates, ``dq_dc^T tau_ff``
  (:mod:`gaitkit.model.root_chart`), and back;
* ground wrenches ``[F; n_O]`` (world axes, moment about the world origin): the reflection of a
  force system maps every point ``r -> M r`` and every force ``f -> M f``, so the moment about the
  origin, a pseudo-vector, maps as ``sum (M r) x (M f) = det(M) M (r x f) = -M n_O``::

      F' = M F,      n_O' = -M n_O + (L e_x) x F'        ((L e_x) x F' = L (0, -F'_z, F'_y))

  and the left and right feet swap (the wrench under the right foot in step 0 is under the left
  foot in step 1);
* ZMP ``p' = M p + L e_x``.

The Pinocchio configuration ``q`` (and ``v``, ``a``) of every sample is recomputed from the
transformed coordinates with :meth:`gaitkit.model.coordinates.CoordinateMap.to_pinocchio`, so the root
quaternion is that of the mirrored pelvis angles, never a reflected quaternion.

Joins: consecutive steps share their boundary sample (heel strike).  Each step after the first
drops its first sample, so times are strictly increasing without duplicates; at a join the stride
keeps the last sample of the step that ends there.  When the step satisfies the symmetry
conditions the coordinates and rates agree at the join (Eq. 33); accelerations, torques and GRF
are not constrained there (the paper's impact discontinuities, Section 7.2.2), so at a join the
stride holds their value at the end of the ending step.

Gait events over the stride (Section 4.1, Table II; see :mod:`gaitkit.walking.gait`): left heel strike 0,
left foot flat and right toe-off ``alpha T``, left heel-off ``alpha T + beta (1 - alpha) T``,
right heel strike ``T``; the second step repeats them with the sides swapped, delayed by ``T``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from gaitkit.model.coordinates import CoordinateMap
from gaitkit.model.dofs import BODY_DOF_NAMES, DOF_NAMES
from gaitkit.model.mirror import mirror_coordinates, mirror_matrix
from gaitkit.model.root_chart import root_coordinates_to_freeflyer_jacobians

__all__ = [
    "EVENT_NAMES",
    "REQUIRED_STEP_KEYS",
    "REFLECTION",
    "GaitEvents",
    "Stride",
    "build_strides",
    "coordinate_forces",
    "gait_events",
    "mirror_step",
    "pinocchio_forces",
    "reflect_point",
    "reflect_wrench",
    "shift_wrench",
    "stride_from_result",
    "symmetry_residual",
]

#: Arrays of ``trajectory.npz`` a step needs (``q`` is optional: recomputed from the coordinates).
REQUIRED_STEP_KEYS = ("t", "coordinates", "v", "a", "tau", "grf_left", "grf_right", "zmp")

#: The sagittal reflection ``M = diag(1, -1, 1)`` (world y -> -y).
REFLECTION = np.diag([1.0, -1.0, 1.0])
REFLECTION.setflags(write=False)

_N = len(DOF_NAMES)
_S, _E = mirror_matrix()
_TX = DOF_NAMES.index("pelvis_tx")


# --------------------------------------------------------------------------- transformations
def shift_wrench(wrench, dx: float) -> np.ndarray:
    """Wrenches ``[F; n_O]`` (..., 6) of force systems translated by ``dx`` along world x.

    Every point moves by ``d = dx e_x``, so ``n_O -> n_O + d x F`` (``d x F = dx (0, -F_z, F_y)``).
    """
    w = np.array(wrench, dtype=float)
    w[..., 4] -= dx * w[..., 2]
    w[..., 5] += dx * w[..., 1]
    return w


def reflect_wrench(wrench, advance: float = 0.0) -> np.ndarray:
    """Wrenches ``[F; n_O]`` (..., 6) reflected through the sagittal plane, then advanced.

    ``F' = M F`` and ``n_O' = -M n_O`` (the moment about the origin is a pseudo-vector:
    ``(M r) x (M f) = det(M) M (r x f)``), then translated by ``advance`` (m) along world x with
    :func:`shift_wrench`.
    """
    w = np.asarray(wrench, dtype=float)
    if w.shape[-1] != 6:
        raise ValueError(f"a wrench has 6 components [F; n], got shape {w.shape}")
    out = np.empty_like(w)
    out[..., :3] = w[..., :3] @ REFLECTION
    out[..., 3:] = -(w[..., 3:] @ REFLECTION)
    return shift_wrench(out, advance)


def reflect_point(p, advance: float = 0.0) -> np.ndarray:
    """Points (..., 3) reflected through the sagittal plane and advanced: ``M p + advance e_x``."""
    p = np.asarray(p, dtype=float)
    out = p @ REFLECTION
    out[..., 0] += advance
    return out


def _root_jacobian(c: np.ndarray) -> np.ndarray:
    """``dq_dc`` (N, 6, 6) of the free-flyer w.r.t. the pelvis coordinates (depends on c only)."""
    zeros = np.zeros((c.shape[0], 6))
    return root_coordinates_to_freeflyer_jacobians(c[:, :6], zeros, zeros).dq_dc


def coordinate_forces(cmap: CoordinateMap, c: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Generalised forces (N, 55) conjugate to gaitkit's coordinates, from Pinocchio's ``tau``.

    Body rows are permuted (``tau[:, idx_v]``); the root rows are ``dq_dc^T tau_ff`` (same power:
    ``tau_ff . v_ff = tau_ff . (dq_dc cd)``).
    """
    tau_c = np.empty((c.shape[0], _N))
    tau_c[:, :6] = np.einsum("nji,nj->ni", _root_jacobian(c), tau[:, :6])
    tau_c[:, 6:] = tau[:, cmap.idx_v]
    return tau_c


def pinocchio_forces(cmap: CoordinateMap, c: np.ndarray, tau_c: np.ndarray) -> np.ndarray:
    """Inverse of :func:`coordinate_forces`: Pinocchio's ``tau`` (N, 55) from coordinate-order forces."""
    tau = np.empty((c.shape[0], cmap.nv))
    J = _root_jacobian(c)
    tau[:, :6] = np.linalg.solve(np.swapaxes(J, 1, 2), tau_c[:, :6, None])[..., 0]
    tau[:, cmap.idx_v] = tau_c[:, 6:]
    return tau


# --------------------------------------------------------------------------- the stride
@dataclass(frozen=True)
class Stride:
    """One or more strides built from a step; every array is time-major with ``n`` samples.

    Attributes
    ----------
    t : (n,) s, from 0 to ``n_steps * step_time``, strictly increasing (no duplicate joins).
    coordinates, coordinate_rates, coordinate_accelerations : (n, 55) in gaitkit's coordinate
        order (rad, m; rad/s, m/s; rad/s², m/s²).
    q : (n, 56), v, a : (n, 55) Pinocchio state recomputed from the coordinates.
    tau : (n, 55) real torques, Pinocchio's v order; tau_coordinates : (n, 55) in coordinate order
        (N·m for rotations, N for translations).
    grf_left, grf_right : (n, 6) ground wrench on each foot ``[F; n_O]``, world axes, about the
        world origin (N, N·m).
    zmp : (n, 3) m, world frame; NaN where no ZMP exists (no vertical ground force).
    step_index : (n,) int, the step each sample belongs to (0, 1, ...).
    step_time, step_length : T (s) and L (m).
    """

    t: np.ndarray
    coordinates: np.ndarray
    coordinate_rates: np.ndarray
    coordinate_accelerations: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    tau: np.ndarray
    tau_coordinates: np.ndarray
    grf_left: np.ndarray
    grf_right: np.ndarray
    zmp: np.ndarray
    step_index: np.ndarray
    step_time: float
    step_length: float
    dof_names: tuple = field(default=DOF_NAMES)

    @property
    def n_steps(self) -> int:
        return int(self.step_index[-1]) + 1

    @property
    def n_strides(self) -> int:
        return self.n_steps // 2

    @property
    def stride_time(self) -> float:
        """Duration of one stride (two steps), s."""
        return 2.0 * self.step_time

    def coordinate(self, name: str) -> np.ndarray:
        """The time series (n,) of coordinate ``name`` (rad or m)."""
        return self.coordinates[:, _dof_index(name)]

    def torque(self, name: str) -> np.ndarray:
        """The generalised force (n,) of coordinate ``name`` (N·m or N)."""
        return self.tau_coordinates[:, _dof_index(name)]


def _dof_index(name: str) -> int:
    try:
        return DOF_NAMES.index(name)
    except ValueError:
        raise KeyError(f"unknown coordinate {name!r}") from None


def _validate_step(arrays: Mapping) -> dict:
    missing = [k for k in REQUIRED_STEP_KEYS if k not in arrays]
    if missing:
        raise ValueError(f"the step arrays lack {', '.join(missing)} (a step needs "
                         f"{', '.join(REQUIRED_STEP_KEYS)}; see gaitkit.outputs.results)")
    step = {k: np.asarray(arrays[k], dtype=float) for k in REQUIRED_STEP_KEYS}
    t = step["t"]
    if t.ndim != 1 or t.size < 2:
        raise ValueError(f"t must be a 1-D array of at least 2 times, got shape {t.shape}")
    n = t.size
    shapes = {"coordinates": (n, _N), "v": (n, _N), "a": (n, _N), "tau": (n, _N), "grf_left": (n, 6),
              "grf_right": (n, 6), "zmp": (n, 3)}
    for key, shape in shapes.items():
        if step[key].shape != shape:
            raise ValueError(f"{key} must have shape {shape} (N = {n} samples of t), got {step[key].shape}")
    for key, value in step.items():
        # the ZMP alone may be NaN: it does not exist where the vertical ground force vanishes,
        # which a best iterate kept from an interrupted solve can reach (the physical formulation
        # is defined there, and its sampled step stores NaN)
        if not np.all(~np.isinf(value) if key == "zmp" else np.isfinite(value)):
            raise ValueError(f"{key} holds non-finite values")
    if abs(t[0]) > 1e-12 or np.any(np.diff(t) <= 0):
        raise ValueError("t must start at 0 (left heel strike) and increase strictly")
    if "q" in arrays:
        step["q"] = np.asarray(arrays["q"], dtype=float)
    if "v_names" in arrays:
        step["v_names"] = [str(s) for s in np.asarray(arrays["v_names"])]
    if "dof_names" in arrays:
        names = tuple(str(s) for s in np.asarray(arrays["dof_names"]))
        if names != DOF_NAMES:
            raise ValueError("dof_names of the step differ from gaitkit's coordinate order (gaitkit.model.dofs)")
    return step


def _prepare(arrays: Mapping, model: pin.Model | None, step_length: float | None):
    """Validated step in coordinate order: (cmap, step_length, dict of t, c, cd, cdd, tau_c, grf_*, zmp)."""
    step = _validate_step(arrays)
    if model is None:
        from gaitkit.model.pinocchio_model import load_model

        model = load_model()
    cmap = CoordinateMap(model)
    if "v_names" in step and [step["v_names"][i] for i in cmap.idx_v] != list(BODY_DOF_NAMES):
        raise ValueError("v_names of the step do not match the model's joint order")
    t, c = step["t"], step["coordinates"]
    if step_length is None:
        step_length = float(c[-1, _TX] - c[0, _TX])
    if not isinstance(step_length, (int, float)) or not math.isfinite(step_length) or step_length <= 0:
        raise ValueError(f"step_length must be a positive number of metres, got {step_length!r}")
    q = step.get("q")
    if q is None or q.shape != (t.size, cmap.nq):
        q = cmap.to_pinocchio(c, np.zeros_like(c), np.zeros_like(c))[0]
    _, cd, cdd = cmap.from_pinocchio(q, step["v"], step["a"])
    prepared = {"t": t, "c": c, "cd": cd, "cdd": cdd, "tau_c": coordinate_forces(cmap, c, step["tau"]),
                "grf_left": step["grf_left"], "grf_right": step["grf_right"], "zmp": step["zmp"]}
    return cmap, float(step_length), prepared


def _transform(step: dict, j: int, step_length: float) -> dict:
    """Step ``j`` of the sequence: step 0 advanced by ``j L``, reflected first if ``j`` is odd."""
    advance = j * step_length
    T = float(step["t"][-1])
    if j % 2:
        return {"t": step["t"] + j * T, "c": mirror_coordinates(step["c"], advance),
                "cd": mirror_coordinates(step["cd"]), "cdd": mirror_coordinates(step["cdd"]),
                "tau_c": mirror_coordinates(step["tau_c"]),
                "grf_left": reflect_wrench(step["grf_right"], advance),
                "grf_right": reflect_wrench(step["grf_left"], advance),
                "zmp": reflect_point(step["zmp"], advance)}
    zmp = step["zmp"].copy()
    zmp[:, 0] += advance
    return {"t": step["t"] + j * T, "c": step["c"] + advance * _E, "cd": step["cd"], "cdd": step["cdd"],
            "tau_c": step["tau_c"], "grf_left": shift_wrench(step["grf_left"], advance),
            "grf_right": shift_wrench(step["grf_right"], advance), "zmp": zmp}


def mirror_step(arrays: Mapping, step_length: float, *, model: pin.Model | None = None) -> dict:
    """The next step of ``arrays``: right heel strike to left heel strike, in the same format.

    Returns a dict like ``trajectory.npz`` (``t`` from 0 to T again, ``coordinates``, ``q``, ``v``,
    ``a``, ``tau``, ``grf_left``, ``grf_right``, ``zmp``, ``dof_names``) holding the reflected step,
    advanced by ``step_length``; all of its samples, including the first (the mirror image of the
    step's t = 0, which a symmetric step reaches at its end).  Mirroring twice advances by 2 L.
    """
    cmap, step_length, step = _prepare(arrays, model, step_length)
    out = _transform(step, 1, step_length)
    q, v, a = cmap.to_pinocchio(out["c"], out["cd"], out["cdd"])
    result = {"t": step["t"].copy(), "coordinates": out["c"], "q": q, "v": v, "a": a,
              "tau": pinocchio_forces(cmap, out["c"], out["tau_c"]), "grf_left": out["grf_left"],
              "grf_right": out["grf_right"], "zmp": out["zmp"], "dof_names": np.array(DOF_NAMES)}
    if "v_names" in arrays:
        result["v_names"] = np.asarray(arrays["v_names"])
    return result


def symmetry_residual(arrays: Mapping, step_length: float, *, model: pin.Model | None = None):
    """How far the step is from the symmetry conditions (33) at its end.

    Returns
    -------
    dc, dcd : (55,) ``c(T) - (S c(0) + L e)`` and ``cd(T) - S cd(0)`` (rad, m; rad/s, m/s): the
        jump of the coordinates and their rates at each join of :func:`build_strides`.
    """
    _, step_length, step = _prepare(arrays, model, step_length)
    dc = step["c"][-1] - mirror_coordinates(step["c"][0], step_length)
    dcd = step["cd"][-1] - mirror_coordinates(step["cd"][0])
    return dc, dcd


def build_strides(arrays: Mapping, n_strides: int = 1, *, step_length: float | None = None,
                  model: pin.Model | None = None) -> Stride:
    """Repeat a step into ``n_strides`` strides (``2 n_strides`` steps) by mirror symmetry.

    Parameters
    ----------
    arrays : the arrays of ``trajectory.npz`` (at least :data:`REQUIRED_STEP_KEYS`; ``q`` is used,
        if present, to recover the coordinate rates of the root exactly).
    n_strides : number of strides (>= 1).
    step_length : L in m; default the step's own advance of ``pelvis_tx``, ``c_tx(T) - c_tx(0)``
        (equal to L when the step satisfies the symmetry conditions).  Prefer the result's input,
        as :func:`stride_from_result` does.
    model : the skeleton's free-flyer model, for :class:`CoordinateMap` (default: the reference
        skeleton; the index maps do not depend on the subject's size).

    Returns
    -------
    Stride with ``2 n_strides (N - 1) + 1`` samples for a step of ``N``.

    Raises
    ------
    ValueError for missing keys, inconsistent shapes, non-finite values or bad arguments.
    """
    if not isinstance(n_strides, (int, np.integer)) or isinstance(n_strides, bool) or n_strides < 1:
        raise ValueError(f"n_strides must be a positive integer, got {n_strides!r}")
    cmap, step_length, step = _prepare(arrays, model, step_length)
    keys = ("t", "c", "cd", "cdd", "tau_c", "grf_left", "grf_right", "zmp")
    parts = {k: [] for k in keys + ("step",)}
    for j in range(2 * int(n_strides)):
        piece = _transform(step, j, step_length)
        keep = slice(0 if j == 0 else 1, None)
        for key in keys:
            parts[key].append(piece[key][keep])
        parts["step"].append(np.full(piece["t"][keep].size, j, dtype=int))
    cat = {k: np.concatenate(v) for k, v in parts.items()}
    q, v, a = cmap.to_pinocchio(cat["c"], cat["cd"], cat["cdd"])
    return Stride(t=cat["t"], coordinates=cat["c"], coordinate_rates=cat["cd"], coordinate_accelerations=cat["cdd"],
                  q=q, v=v, a=a, tau=pinocchio_forces(cmap, cat["c"], cat["tau_c"]),
                  tau_coordinates=cat["tau_c"], grf_left=cat["grf_left"], grf_right=cat["grf_right"],
                  zmp=cat["zmp"], step_index=cat["step"], step_time=float(step["t"][-1]),
                  step_length=step_length)


def stride_from_result(result, n_strides: int = 1, *, model: pin.Model | None = None) -> Stride:
    """:func:`build_strides` for a :class:`gaitkit.outputs.results.WalkResult` or a result directory.

    The step length is the result's input (``inputs.gait.step_length``); the step's duration must
    match ``step_length / speed``.
    """
    from gaitkit.outputs.results import WalkResult, load_result

    if not isinstance(result, WalkResult):
        result = load_result(Path(result))
    gait = _gait_inputs(result.summary)
    T = gait["step_length"] / gait["speed"]
    t = np.asarray(result.arrays.get("t", [np.nan]), dtype=float)
    if t.size and abs(float(t[-1]) - T) > 1e-9 * max(T, 1.0):
        raise ValueError(f"the trajectory lasts {float(t[-1]):.6g} s but the result's gait inputs give a step "
                         f"of {T:.6g} s (step length / speed)")
    return build_strides(result.arrays, n_strides, step_length=gait["step_length"], model=model)


# --------------------------------------------------------------------------- gait events
EVENT_NAMES = ("heel_strike", "foot_flat", "heel_off", "toe_off")


@dataclass(frozen=True)
class GaitEvents:
    """Heel strike, foot flat, heel off and toe off of each foot over ``n_strides`` strides.

    Attributes
    ----------
    step_time : T (s); alpha, beta : the phase fractions (Section 4.1).
    left, right : event name -> tuple of times (s), ascending, within ``[0, 2 n_strides T]``.
    """

    step_time: float
    alpha: float
    beta: float
    n_strides: int
    left: dict
    right: dict

    @property
    def stride_time(self) -> float:
        return 2.0 * self.step_time

    def rows(self) -> list[tuple[float, str, str]]:
        """All events as ``(time, foot, event)`` sorted by time (feet ``"left"``/``"right"``)."""
        out = [(t, foot, name) for foot, table in (("left", self.left), ("right", self.right))
               for name, times in table.items() for t in times]
        return sorted(out, key=lambda r: (r[0], r[1], EVENT_NAMES.index(r[2])))

    def percent(self, time: float) -> float:
        """``time`` as % of the stride that contains it (0 at each left heel strike; the last 100)."""
        k = min(max(int(math.floor(time / self.stride_time + 1e-12)), 0), self.n_strides - 1)
        return 100.0 * (time - k * self.stride_time) / self.stride_time

    def to_dict(self) -> dict:
        return {"step_time_s": self.step_time, "stride_time_s": self.stride_time, "alpha": self.alpha,
                "beta": self.beta, "n_strides": self.n_strides,
                "left": {k: list(v) for k, v in self.left.items()},
                "right": {k: list(v) for k, v in self.right.items()}}


def _gait_inputs(params) -> dict:
    """``speed, step_length, alpha, beta`` from GaitParameters, a result summary or a mapping."""
    if hasattr(params, "alpha") and hasattr(params, "duration"):
        return {"speed": params.speed, "step_length": params.step_length, "alpha": params.alpha,
                "beta": params.beta}
    if not isinstance(params, Mapping):
        raise TypeError(f"expected GaitParameters, a result summary or a mapping of gait inputs, got {params!r}")
    gait = params
    if "inputs" in params:
        gait = params["inputs"].get("gait", {})
    missing = [k for k in ("speed", "step_length", "alpha", "beta") if k not in gait]
    if missing:
        raise ValueError(f"gait inputs lack {', '.join(missing)}")
    out = {k: float(gait[k]) for k in ("speed", "step_length", "alpha", "beta")}
    if not (out["speed"] > 0 and out["step_length"] > 0 and 0 < out["alpha"] < 1 and 0 < out["beta"] < 1):
        raise ValueError(f"invalid gait inputs {out}")
    return out


def gait_events(params, n_strides: int = 1) -> GaitEvents:
    """Gait events of each foot over ``n_strides`` strides starting at left heel strike.

    Parameters
    ----------
    params : :class:`gaitkit.walking.gait.GaitParameters`, a result summary (``result.json``: its
        ``inputs.gait``) or a mapping with ``speed, step_length, alpha, beta``.

    Returns
    -------
    GaitEvents.  Per stride ``k`` (offset ``2 k T``), with ``t_ho = alpha T + beta (1 - alpha) T``:
    left heel strike 0 (and ``2 n T`` at the end), left foot flat ``alpha T``, left heel off
    ``t_ho``, left toe off ``T + alpha T``; right toe off ``alpha T``, right heel strike ``T``,
    right foot flat ``T + alpha T``, right heel off ``T + t_ho``.
    """
    if not isinstance(n_strides, (int, np.integer)) or n_strides < 1:
        raise ValueError(f"n_strides must be a positive integer, got {n_strides!r}")
    g = _gait_inputs(params)
    T = g["step_length"] / g["speed"]
    alpha, beta = g["alpha"], g["beta"]
    ff = alpha * T
    ho = ff + beta * (1.0 - alpha) * T
    # events of the first step, foot that strikes at t = 0 ("lead") and the other ("trail")
    lead = {"heel_strike": 0.0, "foot_flat": ff, "heel_off": ho}
    trail = {"toe_off": ff, "heel_strike": T}
    left = {k: [] for k in EVENT_NAMES}
    right = {k: [] for k in EVENT_NAMES}
    for j in range(2 * int(n_strides)):
        first, second = (left, right) if j % 2 == 0 else (right, left)
        for name, time in lead.items():
            first[name].append(time + j * T)
        for name, time in trail.items():
            if name == "heel_strike":
                continue  # the next step's lead heel strike
            second[name].append(time + j * T)
    left["heel_strike"].append(2 * int(n_strides) * T)
    return GaitEvents(step_time=T, alpha=alpha, beta=beta, n_strides=int(n_strides), left=_frozen(left),
                      right=_frozen(right))


def _frozen(table: dict) -> dict:
    return {name: tuple(float(x) for x in sorted(times)) for name, times in table.items()}
