"""Model options against measured gait: each option's default walk, validated against the shipped reference.

Solves normal walking (1.2 m/s, 0.6 m) once per model option -- the default model, each named
option of ``WalkingSettings`` that changes the model (not the discretisation), and the paper's
formulation -- from the paper's q = 0 start, and validates each result against the shipped
Rajagopal 2016 trial (``gaitkit validate``).  One row per option: status, iterations, objective,
the physics audit, r of hip / knee / ankle angle, of the three sagittal moments, of the vertical
and fore-aft GRF, and the pelvis tilt / obliquity / rotation ranges as multiples of the
measured ones (left limb).  The README's table of model options comes from this bench.

    python scripts/bench_models.py [--only NAME ...] [--work DIR]

Exit status 1 when an option of the physical formulation does not converge or fails its audit
(the paper's formulation is reported as it is: it is not expected to pass).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from gaitkit.outputs.results import save_result
from gaitkit.outputs.validation import validate_result
from gaitkit.runtime import machine_line
from gaitkit.walking.gait import GaitParameters
from gaitkit.walking.problem import WalkingSettings
from gaitkit.walking.solve import predict_walking

#: (name, what it is, WalkingSettings changes)
MODELS = (
    ("default", "the default model (physical formulation, passive moments of Riener & Edrich 1999, "
                "acceleration regularisation 1e-7)", {}),
    ("no-passive", "without passive joint moments: passive_moments='none' (all of the joint torque is effort)",
     {"passive_moments": "none"}),
    ("no-acceleration", "without the acceleration regularisation: acceleration_weight=0 (the effort alone)",
     {"acceleration_weight": 0.0}),
    ("paper", "the paper's formulation as published (Xiang et al. 2009): formulation='paper'",
     {"formulation": "paper"}),
)
ANGLES = ("hip_flex_deg", "knee_flex_deg", "ankle_dorsi_deg")
MOMENTS = ("hip_flex_mom_Nm_kg", "knee_ext_mom_Nm_kg", "ankle_pf_mom_Nm_kg")
RANGES = ("pelvic tilt range", "pelvic obliquity range", "pelvic rotation range")


def main(argv=None) -> int:
    names = [m[0] for m in MODELS]
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", choices=names, default=names, metavar="NAME",
                    help=f"options to run (default all: {', '.join(names)})")
    ap.add_argument("--work", type=Path, default=None, help="directory for the results (default: a temporary one)")
    args = ap.parse_args(argv)
    work = args.work or Path(tempfile.mkdtemp(prefix="gaitkit_models_"))
    work.mkdir(parents=True, exist_ok=True)
    chosen = [m for m in MODELS if m[0] in args.only]
    failed = 0
    rows = []
    for i, (name, what, changes) in enumerate(chosen, 1):
        settings = WalkingSettings(**changes)
        print(f"[{i}/{len(chosen)}] {name}: {what}", flush=True)
        t0 = time.perf_counter()
        res = predict_walking(GaitParameters(), settings, verbose=False)
        wall = time.perf_counter() - t0
        out = save_result(res, work / name, force=True)
        s, audit = res.summary, res.summary["audit"]
        ok = s["success"] and audit["passed"]
        failed += not ok and settings.formulation == "physical"
        rep = validate_result(out)
        r = {k: rep.comparison(k).r for k in ANGLES + MOMENTS + ("grf_vert_BW", "grf_ap_BW")}
        ratio = [rep.ranges[k][0] / rep.ranges[k][1] for k in RANGES]
        verdict = "passed" if audit["passed"] else "FAILED: " + ", ".join(audit["failed"])
        size = s["problem"]
        print(f"  {'converged' if s['success'] else 'NOT CONVERGED (' + s['status'] + ')'}, {s['iterations']} "
              f"iterations, {wall:.1f} s ({size['variables_free']} variables, {size['constraints']} constraints), "
              f"objective {s['objective']:.4f}, audit {verdict}", flush=True)
        rows.append((name, s["objective"], verdict, r, ratio))
    print()
    print(f"{'option':<10} {'objective':>9}  {'audit':<8} {'r hip/knee/ankle':>17} {'r moments h/k/a':>17} "
          f"{'r vGRF':>6} {'r AP':>6}  pelvis ranges x measured (tilt/obliquity/rotation)")
    for name, f, verdict, r, ratio in rows:
        angles = "/".join(f"{r[k]:.2f}" for k in ANGLES)
        moments = "/".join(f"{r[k]:.2f}" for k in MOMENTS)
        print(f"{name:<10} {f:>9.4f}  {verdict.split(':')[0]:<8} {angles:>17} {moments:>17} {r['grf_vert_BW']:>6.2f} "
              f"{r['grf_ap_BW']:>6.2f}  {'/'.join(f'{x:.1f}' for x in ratio)}")
    print(f"reference: {rep.reference_name}; left limb; results in {work}")
    print(machine_line())
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
