"""Walking at other speeds: each speed at the step length of the measured speed-step-length relation.

For every speed (default 0.8, 1.0, 1.2, 1.4, 1.6 m/s) the step length is
``gaitkit.sweep.analysis.measured_step_length`` (L proportional to V^0.5 after apa1984 and the
constant walk ratio of sekiya1998, anchored at the shipped Rajagopal 2016 walk: 0.709 m at
1.253 m/s; full citations in ``gaitkit.sweep.analysis.SOURCES``).  Each case is one cold
``predict_walking`` solve from the paper's q = 0 start with the default settings (or those
given), and the bench prints per speed: step length and duration, problem size, status,
iterations, wall time, objective, the physics audit's verdict (failed checks named), peak
vertical GRF, the swing knee's peak flexion and the pelvis ranges over the stride.

    python scripts/bench_speeds.py [--speeds 0.8:1.6:0.2] [--nodes-per-interval K]
        [--control-points M]

Exit status 1 when a case does not converge or fails its audit.
"""

from __future__ import annotations

import argparse
import time

from gaitkit.runtime import machine_line
from gaitkit.sweep.analysis import MEASURED_RELATION, measured_step_length
from gaitkit.sweep.grid import SweepInputError, parse_axis
from gaitkit.sweep.summary import gait_measures
from gaitkit.walking.gait import GaitParameters
from gaitkit.walking.problem import WalkingSettings
from gaitkit.walking.solve import predict_walking


def _speeds(text: str) -> tuple[float, ...]:
    """The speeds of ``--speeds``, parsed as a sweep's speed axis (``0.8,1.2`` or ``0.8:1.6:0.2``)."""
    try:
        return parse_axis("speed", text)
    except SweepInputError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speeds", type=_speeds, default=(0.8, 1.0, 1.2, 1.4, 1.6),
                    help="m/s: a list (0.8,1.2) or a range (0.8:1.6:0.2)")
    ap.add_argument("--control-points", type=int, default=None)
    ap.add_argument("--nodes-per-interval", type=int, default=None)
    args = ap.parse_args(argv)
    settings = WalkingSettings(control_points=args.control_points, nodes_per_interval=args.nodes_per_interval)
    print(f"step length from {MEASURED_RELATION['label']}; settings: control_points {settings.control_points}, "
          f"nodes_per_interval {settings.nodes_per_interval}", flush=True)
    try:  # every case's inputs checked before the first solve
        gaits = [GaitParameters(speed=v, step_length=round(float(measured_step_length(v)), 3)) for v in args.speeds]
    except ValueError as err:
        ap.error(str(err))
    failed = 0
    for gait in gaits:
        t0 = time.perf_counter()
        res = predict_walking(gait, settings, verbose=False)
        wall = time.perf_counter() - t0
        s = res.summary
        size = s["problem"]
        audit = s["audit"]
        ok = s["success"] and audit["passed"]
        failed += not ok
        g = gait_measures(res.arrays, s)
        verdict = "audit passed" if audit["passed"] else "audit FAILED: " + ", ".join(audit["failed"])
        print(f"speed {gait.speed:.2f} m/s  L {gait.step_length:.3f} m  T {gait.duration:.3f} s  "
              f"({size['variables_free']} variables, {size['constraints']} constraints, {size['nodes']} nodes): "
              f"{'converged' if s['success'] else 'NOT CONVERGED (' + s['status'] + ')'}, {s['iterations']} iterations, "
              f"{wall:.1f} s, objective {s['objective']:.4f}, {verdict}; peak vGRF {g['peak_vgrf_bw']:.2f} BW, "
              f"knee swing peak {g['knee_swing_peak_deg']:.1f} deg, pelvis tilt/list/rotation ranges "
              f"{g['pelvis_tilt_range_deg']:.1f}/{g['pelvis_list_range_deg']:.1f}/{g['pelvis_rotation_range_deg']:.1f} deg",
              flush=True)
    print(f"passed: {len(args.speeds) - failed}/{len(args.speeds)} (converged and audit passed)")
    print(machine_line())
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
