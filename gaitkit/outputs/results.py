"""A walking result as plain data, saved as ``result.json`` + ``trajectory.npz`` (never pickle).

Directory format (``FORMAT_VERSION``):

``result.json``
    ``format_version``, ``inputs`` (speed, step length, alpha, beta, step width, backpack,
    subject, preset, control points, grid), ``urdf`` (path relative to the project root and its
    SHA-256), ``solver`` (name and settings), ``success`` (bool), ``status``, ``message``,
    ``iterations``, ``wall_time_s``, ``objective`` (and ``objective_terms``: its ``effort`` and
    ``acceleration`` parts), ``max_violation``, ``kkt_residual``,
    ``n_active_constraints``, ``most_violated`` (name, value), ``refinement`` (rounds of the
    audit-driven refinement) and, for a failed or interrupted
    solve, ``best_iterate: true``.
``trajectory.npz``
    on a uniform output grid over the step (``t[0] = 0``, ``t[-1] = T``): ``t`` (N,), ``q`` (N, 56)
    in Pinocchio's configuration order for the URDF with a free-flyer root, ``v`` (N, 55),
    ``a`` (N, 55), ``tau`` (N, 55) real torques after the GRF is applied (Pinocchio's v order),
    the net joint moments; ``tau_passive`` (N, 55) their passive part (zero without a passive-moment
    model; optional: results written before it lack it),
    ``grf_left``, ``grf_right`` (N, 6): the wrench the ground exerts on that foot, world axes,
    about the world origin, force then moment; ``zmp`` (N, 3) world frame; ``coordinates`` (N, 55)
    in gaitkit's coordinate order; ``dof_names`` (55,) gaitkit's coordinate names;
    ``v_names`` (55,) the names of Pinocchio's v entries; ``control_points`` (m, 55).
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

FORMAT_VERSION = 1
REQUIRED_ARRAYS = ("t", "q", "v", "a", "tau", "grf_left", "grf_right", "zmp", "coordinates", "control_points",
                   "dof_names")


@dataclass
class WalkResult:
    """Everything a walking solve produced, in memory (plain data)."""

    summary: dict
    arrays: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return bool(self.summary.get("success"))

    def __getitem__(self, key):
        return self.arrays[key]


def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 16), b""):
            h.update(chunk)
    return h.hexdigest()


def save_result(result: WalkResult, directory: str | Path, *, force: bool = False) -> Path:
    """Write ``result.json`` and ``trajectory.npz`` into ``directory``.

    An existing result there is not overwritten unless ``force``; the files are written to
    temporary names first and renamed, so an interrupted save leaves no half file.
    """
    directory = Path(directory)
    if (directory / "result.json").exists() and not force:
        raise FileExistsError(f"{directory} already holds a result; pass --force to overwrite it")
    directory.mkdir(parents=True, exist_ok=True)
    summary = dict(result.summary, format_version=FORMAT_VERSION)
    arrays = {k: np.asarray(v) for k, v in result.arrays.items()}
    tmp_npz = directory / "trajectory.tmp.npz"
    np.savez_compressed(tmp_npz, **arrays)
    os.replace(tmp_npz, directory / "trajectory.npz")
    tmp_json = directory / "result.json.tmp"
    tmp_json.write_text(json.dumps(_jsonable(summary), indent=2, sort_keys=True) + "\n")
    os.replace(tmp_json, directory / "result.json")
    return directory


def load_result(directory: str | Path) -> WalkResult:
    """Read a result directory; a clear error for missing files or an unknown format version."""
    directory = Path(directory)
    missing = [n for n in ("result.json", "trajectory.npz") if not (directory / n).is_file()]
    if missing:
        raise FileNotFoundError(f"{directory} is not a gaitkit result directory: missing {', '.join(missing)}")
    try:
        summary = json.loads((directory / "result.json").read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{directory}/result.json is not valid JSON ({exc.msg}, line {exc.lineno})") from None
    if not isinstance(summary, dict):
        raise ValueError(f"{directory}/result.json does not hold a gaitkit result (expected a JSON object)")
    version = summary.get("format_version")
    if version != FORMAT_VERSION:
        raise ValueError(f"{directory}/result.json has format version {version!r}; "
                         f"this gaitkit reads version {FORMAT_VERSION}")
    try:
        with np.load(directory / "trajectory.npz", allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except (zipfile.BadZipFile, EOFError, ValueError, OSError, KeyError) as exc:
        raise ValueError(f"{directory}/trajectory.npz is truncated or corrupt ({type(exc).__name__}: {exc}); "
                         f"solve again with gaitkit walk --force") from None
    missing = [k for k in REQUIRED_ARRAYS if k not in arrays]
    if missing:
        raise ValueError(f"{directory}/trajectory.npz lacks {', '.join(missing)}")
    n = arrays["t"].shape[0]
    for key, width in (("q", 56), ("v", 55), ("a", 55), ("tau", 55), ("grf_left", 6), ("grf_right", 6),
                       ("zmp", 3), ("coordinates", 55)):
        if arrays[key].shape != (n, width):
            raise ValueError(f"{directory}/trajectory.npz: {key} has shape {arrays[key].shape}, expected ({n}, {width})")
    return WalkResult(summary=summary, arrays=arrays)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, float) and not np.isfinite(x):
        return None
    if hasattr(x, "__dataclass_fields__"):
        return _jsonable(asdict(x))
    return x
