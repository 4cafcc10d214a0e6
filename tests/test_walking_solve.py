"""Checks on solutions of the walking problem (reduced sizes; one full solve marked slow).

Physics and the paper's conditions, on the solved step: every constraint within tolerance, the
symmetry of Eq. (33), the ZMP inside the support polygon at every node, the vertical GRF impulse
over the step equal to body weight x T, the root residual of the real torques ~0, the knee at
mid-swing in 60 +/- 5 deg, the right heel one step length ahead of the left heel, and an upright
trunk after effort minimisation.
"""

import math

import numpy as np
import pinocchio as pin
import pytest

from gaitkit.dofs import DOF_NAMES
from gaitkit.gait import GaitParameters, polygon_halfplanes
from gaitkit.mirror import mirror_coordinates
from gaitkit.model import create_data, frame_id
from gaitkit.results import load_result, save_result
from gaitkit.sqp import SQPSettings
from gaitkit.walking.problem import WalkingProblem, WalkingSettings
from gaitkit.walking.solve import predict_walking

TOL = 1e-3
SMALL = WalkingSettings(formulation="paper", control_points=5, nodes_per_interval=2)


@pytest.fixture(scope="module")
def solved():
    """Feasibility phase, then 25 iterations of effort minimisation (a reduced problem: seconds)."""
    return predict_walking(GaitParameters(), SMALL, sqp_settings=SQPSettings(max_iterations=25), verbose=False)


@pytest.fixture(scope="module")
def problem():
    return WalkingProblem(GaitParameters(), SMALL)


def check_step(result, problem, *, upright=True):
    x = result["x"]
    viol = problem.violation(x)
    worst = problem.most_violated(x, 3)
    assert viol.max() <= TOL * 1.0001, worst
    gp = problem.gait_params
    c = result["coordinates"]
    t = result["t"]
    # symmetry (33): the final posture is the mirrored initial one, one step ahead
    np.testing.assert_allclose(c[-1], mirror_coordinates(c[0], gp.step_length), atol=2 * TOL)
    # ZMP inside the support polygon at every node (Eq. 30)
    ev = problem.evaluate(x)
    for k, zmp in enumerate(ev.nodes["zmp"]):
        G, h = polygon_halfplanes(problem.gait.support_polygon(problem.modes[k]))
        assert np.all(G @ zmp[:2] <= h + TOL), f"node {k}: ZMP {zmp[:2]} outside"
    # vertical impulse = m g T (the COM's vertical velocity repeats by symmetry)
    mass = pin.computeTotalMass(problem.model)
    fz = result["grf_left"][:, 2] + result["grf_right"][:, 2]
    impulse = np.trapezoid(fz, t) if hasattr(np, "trapezoid") else np.trapz(fz, t)
    assert impulse == pytest.approx(mass * 9.81 * gp.duration, rel=0.02)
    # real torques: the root's generalised forces vanish once the GRF is applied
    weight = mass * 9.81
    assert np.abs(result["tau"][:, :3]).max() < 1e-8 * weight
    assert np.abs(result["tau"][:, 3:6]).max() < 1e-8 * weight
    # ground clearance (34): knee at mid-swing
    P = problem.control_points(x)
    B, _, _ = problem.basis.matrices(np.array([gp.t_mid_swing]))
    knee = math.degrees((B @ P)[0, DOF_NAMES.index("knee_angle_r")])
    assert 55 - 0.1 <= knee <= 65 + 0.1
    # the right heel lands one step length ahead of the left heel strike (35)
    model, data = problem.model, create_data(problem.model)
    q = result["q"]
    pin.framesForwardKinematics(model, data, q[0])
    heel_l0 = data.oMf[frame_id(model, "heel_l")].translation.copy()
    pin.framesForwardKinematics(model, data, q[-1])
    heel_rT = data.oMf[frame_id(model, "heel_r")].translation.copy()
    assert heel_rT[0] - heel_l0[0] == pytest.approx(gp.step_length, abs=2 * TOL)
    assert abs(heel_rT[2]) < 2 * TOL and abs(heel_l0[2]) < 2 * TOL
    if upright:
        # the trunk (thorax axis) stays near vertical over the step.  Not a constraint of the
        # paper: an outcome that depends on the local minimum reached (the trunk posture costs
        # little normalised torque).  Measured on the reduced problem's converged solutions:
        # 14.8-20.1 deg at most over the step across solver versions and processes, so the
        # bound is 25 deg (a falling or folded trunk, 40 deg and more, still fails).
        fid = model.getFrameId("thorax", pin.BODY)
        for qk in q:
            pin.framesForwardKinematics(model, data, qk)
            axis = data.oMf[fid].rotation[:, 2]
            assert math.degrees(math.acos(min(1.0, axis[2]))) < 25.0


def test_solution_satisfies_the_papers_conditions(solved, problem):
    assert solved.summary["phases"][0]["phase"] == "feasibility"
    assert solved.summary["phases"][0]["success"], solved.summary["phases"][0]["message"]
    check_step(solved, problem)


def test_effort_decreases_from_the_feasible_point(solved):
    phases = solved.summary["phases"]
    first_objective = phases[1].get("objective")  # after the first optimisation run
    # restarts continue from the best iterate (least merit), whose effort may differ slightly
    assert solved.summary["objective"] <= 1.01 * first_objective
    # the result says truthfully whether it converged
    assert solved.summary["success"] == (phases[-1]["success"] and phases[0]["success"])
    assert [p["phase"] for p in phases][:2] == ["feasibility", "optimize"]
    assert solved.summary["best_iterate"] == (not solved.summary["success"])


def test_result_round_trip_and_no_overwrite(solved, tmp_path):
    out = save_result(solved, tmp_path / "walk")
    back = load_result(out)
    np.testing.assert_array_equal(back["q"], solved["q"])
    assert back.summary["success"] == solved.summary["success"]
    assert back["q"].shape == (101, 56) and back["tau"].shape == (101, 55)
    assert back["t"][0] == 0.0 and back["t"][-1] == pytest.approx(0.5)
    with pytest.raises(FileExistsError, match="--force"):
        save_result(solved, out)


def test_interrupt_keeps_the_best_iterate(problem):
    calls = {"n": 0}

    def interrupt(record):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt

    res = predict_walking(GaitParameters(), SMALL, sqp_settings=SQPSettings(max_iterations=50), verbose=False,
                          callback=interrupt)
    assert res.summary["status"] == "interrupted" and not res.success and res.summary["best_iterate"]
    assert np.all(np.isfinite(res["q"]))


def test_bad_solver_name():
    with pytest.raises(ValueError, match="unknown solver 'ipopt'"):
        predict_walking(solver="ipopt")


@pytest.mark.slow
def test_full_solve_converges():
    """The reduced problem solved to the paper's tolerances (about a minute on 2 cores)."""
    res = predict_walking(GaitParameters(), SMALL, sqp_settings=SQPSettings(max_iterations=400), verbose=False)
    assert res.success, res.summary["message"]
    check_step(res, WalkingProblem(GaitParameters(), SMALL))


def test_contact_drift_is_zero_at_the_contact_nodes_and_reported_between(solved, problem):
    from gaitkit.walking.output import contact_drift

    x = solved["x"]
    at_nodes = contact_drift(problem, x, problem.t_nodes[problem.contact_nodes][:-1])
    assert at_nodes["max_height_m"] <= TOL * 1.0001
    assert at_nodes["max_speed_m_s"] <= 3 * TOL  # z, vy, vz of each point and vx of the first (29)
    between = solved.summary["contact_drift"]
    assert between == contact_drift(problem, x)
    assert between["max_height_m"] >= at_nodes["max_height_m"]
    assert between["max_speed_m_s"] >= at_nodes["max_speed_m_s"]
    name, t = between["speed_at"]
    assert name in problem.gait.mode_at(t).contacts



def test_walking_settings_default_and_pass_changes_through():
    from gaitkit.walking.solve import WALKING_ITERATIONS_PER_RUN, walking_sqp_settings

    s = walking_sqp_settings()
    assert s.max_iterations == WALKING_ITERATIONS_PER_RUN and not s.second_order_correction
    assert SQPSettings().second_order_correction        # the general SQP keeps its default
    t = walking_sqp_settings(max_iterations=7, second_order_correction=True, verbose=True)
    assert (t.max_iterations, t.second_order_correction, t.verbose) == (7, True, True)
    with pytest.raises(TypeError):
        walking_sqp_settings(no_such_option=1)


@pytest.mark.slow
def test_default_physical_solve_converges_with_feet_pushing_from_under_themselves():
    """The default formulation solved (about a minute on 2 cores): equilibrium and the audit."""
    res = predict_walking(GaitParameters(), WalkingSettings(), verbose=False)
    assert res.success, res.summary["message"]
    problem = WalkingProblem(GaitParameters(), WalkingSettings())
    mass = pin.computeTotalMass(problem.model)
    t = res["t"]
    fz = res["grf_left"][:, 2] + res["grf_right"][:, 2]
    impulse = np.trapezoid(fz, t) if hasattr(np, "trapezoid") else np.trapz(fz, t)
    assert impulse == pytest.approx(mass * 9.81 * problem.gait_params.duration, rel=0.02)
    assert np.abs(res["tau"][:, :6]).max() < 1e-6 * np.abs(res["tau"]).max()  # the root is balanced
    # in double support each loaded foot pushes from its own contact line, not from the ZMP
    for k, tk in enumerate(t):
        mode = problem.dynamics_mode(tk)
        if len(mode.support) != 2:
            continue
        for point in mode.support:
            w = res["grf_left" if point.endswith("_l") else "grf_right"][k]
            if w[2] > 0.05 * mass * 9.81:
                assert -w[4] / w[2] == pytest.approx(problem.gait.contact_target(point, mode)[0], abs=1e-9)
    checks = {c["name"]: c for c in res.summary["audit"]["checks"]}
    for name in ("torque_ratio", "contact_slip_speed", "friction_required"):
        assert checks[name]["passed"], checks[name]
