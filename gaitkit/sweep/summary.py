"""The summary table of a sweep: one row per case, rebuilt from the case directories alone.

``OUT/summary.parquet`` and ``OUT/summary.csv`` hold the same rows (grid order) and columns
(:data:`COLUMNS`: name, type, unit, meaning).  The gait measures are computed from each case's
``trajectory.npz`` (:func:`gait_measures`); a case without a trajectory (its solve raised or
was killed before a first iterate) has them empty and keeps its reason.

Columns that depend on the machine or on which worker ran a case (:data:`TIMING_COLUMNS`) are
the only ones that may differ between two runs of the same sweep.
"""

from __future__ import annotations

import csv
import functools
import json
import math
import os
from pathlib import Path

import numpy as np

#: (name, pyarrow type, unit, meaning) of every summary column, in order
COLUMNS = (
    ("case_id", "string", "", "case directory under cases/"),
    ("speed", "float64", "m/s", "walking speed V"),
    ("step_length", "float64", "m", "step length L"),
    ("backpack_kg", "float64", "kg", "backpack mass (0: none)"),
    ("height", "float64", "m", "subject stature"),
    ("mass", "float64", "kg", "subject body mass"),
    ("parent", "string", "", "grid parent in the continuation tree (empty: the root or no continuation)"),
    ("warm_start", "string", "", "case whose solution started this one (empty: cold start from q = 0)"),
    ("status", "string", "", "solved, failed (best iterate kept), timeout, or error (no iterate)"),
    ("success", "bool", "", "the solver converged"),
    ("reason", "string", "", "why the case failed (empty when solved)"),
    ("audit_passed", "bool", "", "the physics audit of the step passed"),
    ("audit_failed", "string", "", "names of the failed audit checks, comma-separated"),
    ("objective", "float64", "s", "the objective minimised: effort plus the acceleration regularisation"),
    ("effort", "float64", "s", "dynamic effort of the step, int sum (tau/tau_max)^2 dt (Eq. 26)"),
    ("effort_per_distance", "float64", "s/m", "effort / step length"),
    ("max_violation", "float64", "", "largest constraint violation"),
    ("iterations", "int64", "", "SQP iterations, all phases"),
    ("peak_vgrf_bw", "float64", "BW", "peak vertical ground force under one foot / body weight"),
    ("knee_swing_peak_deg", "float64", "deg", "peak knee flexion of the swing (right) leg"),
    ("trunk_lean_mean_deg", "float64", "deg", "mean forward lean of the thorax in the world over the stride "
                                              "(gaitkit.outputs.validation.trunk_orientation)"),
    ("spine_flexion_mean_deg", "float64", "deg", "mean forward bending of the spine: -(sum of spine extensions)"),
    ("pelvis_tilt_range_deg", "float64", "deg", "range of pelvic tilt over the stride"),
    ("pelvis_list_range_deg", "float64", "deg", "range of pelvic list (obliquity) over the stride"),
    ("pelvis_rotation_range_deg", "float64", "deg", "range of pelvic rotation over the stride"),
    ("wall_time_s", "float64", "s", "solver wall time of the case"),
    ("case_wall_s", "float64", "s", "wall time of the case's process (start-up, solve, audit, write)"),
    ("worker", "string", "", "Dask worker that ran the case"),
)
COLUMN_NAMES = tuple(c[0] for c in COLUMNS)
#: columns that depend on the machine and the schedule, not on the inputs
TIMING_COLUMNS = ("wall_time_s", "case_wall_s", "worker")
SPINE_EXTENSIONS = ("lumbar_extension", "thoracolumbar_extension", "midthoracic_extension",
                    "upperthoracic_extension")


@functools.lru_cache(maxsize=16)
def _model(height, mass):
    from gaitkit.model.pinocchio_model import load_model

    return load_model(height=height, mass=mass)


def trunk_lean_mean(arrays: dict, summary: dict) -> float:
    """Mean forward lean of the thorax in the world over the stride (deg), as ``gaitkit
    validate`` reports it (:func:`gaitkit.outputs.validation.trunk_orientation`)."""
    from gaitkit.outputs.results import WalkResult
    from gaitkit.outputs.stride import stride_from_result
    from gaitkit.outputs.validation import trunk_orientation

    subject = summary["inputs"]["settings"]
    model = _model(subject.get("height"), subject.get("mass"))
    stride = stride_from_result(WalkResult(summary=summary, arrays=arrays), n_strides=1, model=model)
    return float(np.mean(trunk_orientation(stride, model)[:, 0]))


def gait_measures(arrays: dict, summary: dict) -> dict:
    """Key gait measures of one result (its arrays and ``result.json`` summary).

    The stride is the step and its mirror image (Eq. 33), so ranges are over the whole stride;
    means are over the step (the sagittal angles are the same in both steps), the trunk's lean
    over the stride."""
    from gaitkit.model.dofs import DOF_NAMES
    from gaitkit.dynamics.loads import G
    from gaitkit.model.mirror import mirror_coordinates

    idx = {n: i for i, n in enumerate(DOF_NAMES)}
    c = np.asarray(arrays["coordinates"], dtype=float)
    t = np.asarray(arrays["t"], dtype=float)
    gait = summary["inputs"]["gait"]
    stride = np.vstack([c, mirror_coordinates(c, gait["step_length"])[1:]])
    deg = np.degrees
    weight = summary["inputs"]["subject"]["mass"] * G
    fz = max(float(np.max(arrays["grf_left"][:, 2])), float(np.max(arrays["grf_right"][:, 2])))
    swing = t >= gait["alpha"] * t[-1]
    ext = sum(c[:, idx[n]] for n in SPINE_EXTENSIONS)
    return {
        "peak_vgrf_bw": fz / weight,
        "knee_swing_peak_deg": float(deg(np.max(c[swing, idx["knee_angle_r"]]))),
        "trunk_lean_mean_deg": trunk_lean_mean(arrays, summary),
        "spine_flexion_mean_deg": float(-deg(np.mean(ext))),
        "pelvis_tilt_range_deg": float(deg(np.ptp(stride[:, idx["pelvis_tilt"]]))),
        "pelvis_list_range_deg": float(deg(np.ptp(stride[:, idx["pelvis_list"]]))),
        "pelvis_rotation_range_deg": float(deg(np.ptp(stride[:, idx["pelvis_rotation"]]))),
    }


def _finite(x):
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def case_row(case_dir: Path) -> dict:
    """The summary row of one case directory (its ``case.json`` and, if any, its result)."""
    from gaitkit.outputs.results import load_result
    from gaitkit.model.skeleton import REFERENCE_HEIGHT, REFERENCE_MASS

    case_dir = Path(case_dir)
    rec = json.loads((case_dir / "case.json").read_text())
    inp = rec["inputs"]
    row = {name: None for name in COLUMN_NAMES}
    row.update(case_id=rec["id"], speed=inp["speed"], step_length=inp["step_length"], backpack_kg=inp["backpack"],
               height=inp["height"] if inp["height"] is not None else REFERENCE_HEIGHT,
               mass=inp["mass"] if inp["mass"] is not None else REFERENCE_MASS,
               parent=rec.get("parent") or "", warm_start=rec.get("warm_start") or "", status=rec["status"],
               success=rec["status"] == "solved", reason=rec.get("reason") or "",
               case_wall_s=_finite(rec.get("case_wall_s")), worker=rec.get("worker") or "")
    if (case_dir / "result.json").is_file():
        res = load_result(case_dir)
        s = res.summary
        row.update(success=bool(s["success"]), audit_passed=bool(s["audit"]["passed"]),
                   audit_failed=",".join(s["audit"]["failed"]), objective=_finite(s["objective"]),
                   max_violation=_finite(s["max_violation"]), iterations=int(s["iterations"]),
                   wall_time_s=_finite(s["wall_time_s"]), height=s["inputs"]["subject"]["height"],
                   mass=s["inputs"]["subject"]["mass"])
        # results written before the objective had terms: all of it was effort
        row["effort"] = _finite((s.get("objective_terms") or {}).get("effort", s["objective"]))
        if row["effort"] is not None:
            row["effort_per_distance"] = row["effort"] / inp["step_length"]
        row.update({k: _finite(v) for k, v in gait_measures(res.arrays, s).items()})
    return row


def build_rows(out: Path, case_ids) -> list[dict]:
    """Rows of the cases of ``case_ids`` that have a directory, in that order."""
    cases = Path(out) / "cases"
    return [case_row(cases / cid) for cid in case_ids if (cases / cid / "case.json").is_file()]


def _schema():
    import pyarrow as pa

    types = {"string": pa.string(), "float64": pa.float64(), "int64": pa.int64(), "bool": pa.bool_()}
    return pa.schema([pa.field(name, types[kind], metadata={"unit": unit, "meaning": meaning})
                      for name, kind, unit, meaning in COLUMNS])


def to_table(rows: list[dict]):
    """The rows as a pyarrow Table with the summary schema."""
    import pyarrow as pa

    return pa.Table.from_pylist(rows, schema=_schema())


def write_summary(out: Path, rows: list[dict]) -> tuple[Path, Path]:
    """Write ``summary.parquet`` and ``summary.csv`` (temporary names, then renamed)."""
    import pyarrow.parquet as pq

    out = Path(out)
    pq_path, csv_path = out / "summary.parquet", out / "summary.csv"
    tmp = out / f".summary.{os.getpid()}.parquet"
    pq.write_table(to_table(rows), tmp)
    os.replace(tmp, pq_path)
    tmp = out / f".summary.{os.getpid()}.csv"
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMN_NAMES)
        for row in rows:
            w.writerow(["" if row[n] is None else (repr(row[n]) if isinstance(row[n], float) else row[n])
                        for n in COLUMN_NAMES])
    os.replace(tmp, csv_path)
    return pq_path, csv_path


def read_summary(out) -> list[dict]:
    """The rows of ``OUT/summary.parquet``."""
    import pyarrow.parquet as pq

    path = Path(out) / "summary.parquet"
    if not path.is_file():
        raise FileNotFoundError(f"{out} has no summary.parquet (run the sweep first)")
    return pq.read_table(path).to_pylist()


def without_timings(rows: list[dict]) -> list[dict]:
    """The rows without :data:`TIMING_COLUMNS` (what two runs of one sweep must agree on)."""
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]
