"""A stride from one step by the mirror symmetry of Eq. (33): kinematics, dynamics and GRF."""

import numpy as np
import pinocchio as pin
import pytest

from gaitkit.model.coordinates import CoordinateMap
from gaitkit.model.dofs import DOF_NAMES
from gaitkit.model.mirror import mirror_coordinates, mirror_matrix
from gaitkit.model.pinocchio_model import create_data
from gaitkit.outputs.stride import (REFLECTION, build_strides, gait_events, mirror_step, reflect_point, reflect_wrench,
                            shift_wrench, stride_from_result, symmetry_residual)
from gaitkit.dynamics.two_step import two_step
from gaitkit.walking.problem import WalkingProblem, WalkingSettings
from _helpers import symmetric_step

N_SAMPLES = 101
SIDE_SWAP = {"l": "r", "r": "l"}


@pytest.fixture(scope="module")
def problem():
    return WalkingProblem(settings=WalkingSettings(formulation="paper"))  # synthetic steps: the split never pulls



@pytest.fixture(scope="module")
def step(problem):
    return symmetric_step(problem, n_samples=N_SAMPLES)


@pytest.fixture(scope="module")
def stride(problem, step):
    return build_strides(step, 1, step_length=problem.gait_params.step_length, model=problem.model)


def mirrored_mode(support):
    return tuple(name[:-1] + SIDE_SWAP[name[-1]] for name in support)


def test_stride_samples_times_and_first_step(step, stride):
    n = N_SAMPLES
    T = step["t"][-1]
    assert stride.t.shape == (2 * (n - 1) + 1,) and stride.n_steps == 2 and stride.n_strides == 1
    np.testing.assert_allclose(stride.t, np.linspace(0.0, 2 * T, 2 * n - 1), atol=1e-14)
    assert np.all(np.diff(stride.t) > 0)  # no duplicate sample at the join
    np.testing.assert_array_equal(stride.step_index, np.r_[np.zeros(n, int), np.ones(n - 1, int)])
    # the first step is the input, its Pinocchio state recomputed from the coordinates
    for key in ("coordinates", "v", "a", "tau", "grf_left", "grf_right", "zmp"):
        np.testing.assert_allclose(getattr(stride, key)[:n], step[key], atol=1e-9, err_msg=key)
    quat_dot = np.abs(np.sum(stride.q[:n, 3:7] * step["q"][:, 3:7], axis=1))
    np.testing.assert_allclose(quat_dot, 1.0, atol=1e-12)
    np.testing.assert_allclose(stride.q[:n, 7:], step["q"][:, 7:], atol=1e-12)


def test_second_step_is_the_mirror_map_of_the_first(problem, step, stride):
    """The construction itself, on any step: c' = S c + L e, rates S cd, torques S tau, feet swapped."""
    n, L = N_SAMPLES, problem.gait_params.step_length
    cmap = CoordinateMap(problem.model)
    second = slice(n, None)  # samples T + t_i, i = 1..n-1
    _, cd, cdd = cmap.from_pinocchio(step["q"], step["v"], step["a"])
    np.testing.assert_allclose(stride.coordinates[second], mirror_coordinates(step["coordinates"][1:], L), atol=1e-12)
    np.testing.assert_allclose(stride.coordinate_rates[second], mirror_coordinates(cd[1:]), atol=1e-9)
    np.testing.assert_allclose(stride.coordinate_accelerations[second], mirror_coordinates(cdd[1:]), atol=1e-8)
    body = cmap.idx_v
    S, _ = mirror_matrix()
    tau_body = np.c_[np.zeros((n, 6)), step["tau"][:, body]]
    np.testing.assert_allclose(stride.tau_coordinates[second, 6:], (tau_body @ S.T)[1:, 6:], atol=1e-9)
    np.testing.assert_allclose(stride.tau[second][:, :6], 0.0, atol=1e-6)  # root rows stay ~0
    # left/right swap and the reflection M = diag(1, -1, 1) of the force
    np.testing.assert_allclose(stride.grf_left[second, :3], step["grf_right"][1:, :3] @ REFLECTION, atol=1e-9)
    np.testing.assert_allclose(stride.grf_right[second, :3], step["grf_left"][1:, :3] @ REFLECTION, atol=1e-9)
    np.testing.assert_allclose(stride.zmp[second], step["zmp"][1:] @ REFLECTION + [L, 0, 0], atol=1e-12)


def test_mirrored_torques_and_grf_are_the_inverse_dynamics_of_the_mirrored_motion(problem, step, stride):
    """Independent check of the reflection rules: the two-step algorithm at the mirrored state,
    with the mirrored contact mode, gives the stride's torques, ground wrenches and ZMP."""
    model, data = problem.model, create_data(problem.model)
    n = N_SAMPLES
    for i in (1, 10, 25, 50, 75, n - 2):  # samples of the second step (local time t_i)
        k = n - 1 + i
        mode = mirrored_mode(problem.gait.mode_at(step["t"][i]).support)
        r = two_step(model, data, stride.q[k], stride.v[k], stride.a[k], mode=mode, derivatives=False)
        np.testing.assert_allclose(stride.tau[k], r.tau, atol=1e-7, err_msg=f"sample {i}")
        grf = {"l": np.zeros(6), "r": np.zeros(6)}
        for row, fid in enumerate(r.frame_ids):
            if fid >= 0:
                grf[model.frames[int(fid)].name[-1]] += r.grf[row]
        np.testing.assert_allclose(stride.grf_left[k], grf["l"], atol=1e-7)
        np.testing.assert_allclose(stride.grf_right[k], grf["r"], atol=1e-7)
        np.testing.assert_allclose(stride.zmp[k], r.zmp, atol=1e-10)


def test_markers_of_the_second_step_reflect_their_partners(problem, step, stride):
    """p_l(T + t) = M p_r(t) + L e_x and p_r(T + t) = M p_l(t) + L e_x for every sided frame."""
    model, data = problem.model, create_data(problem.model)
    L, n = problem.gait_params.step_length, N_SAMPLES
    sided = [f.name for f in model.frames if f.name[-2:] in ("_l", "_r")]
    assert {"heel_r", "ball_r", "toe_r", "heel_l", "toe_l"} <= set(sided)
    ids = {name: model.getFrameId(name) for name in sided}
    for i in (1, 30, 60, n - 1):
        pin.framesForwardKinematics(model, data, stride.q[i])
        first = {name: data.oMf[fid].translation.copy() for name, fid in ids.items()}
        pin.framesForwardKinematics(model, data, stride.q[n - 1 + i])
        for name, fid in ids.items():
            partner = name[:-1] + SIDE_SWAP[name[-1]]
            if partner not in first:
                continue
            expected = REFLECTION @ first[partner] + [L, 0.0, 0.0]
            np.testing.assert_allclose(data.oMf[fid].translation, expected, atol=1e-10, err_msg=name)


def test_symmetric_step_joins_continuously(problem, step, stride):
    L, n = problem.gait_params.step_length, N_SAMPLES
    dc, dcd = symmetry_residual(step, L, model=problem.model)
    assert np.abs(dc).max() < 1e-12 and np.abs(dcd).max() < 1e-9
    nxt = mirror_step(step, L, model=problem.model)
    # the next step starts where the stride joins (sample n - 1) and goes on as the stride does
    np.testing.assert_allclose(nxt["coordinates"][0], stride.coordinates[n - 1], atol=1e-12)
    np.testing.assert_allclose(nxt["v"][0], stride.v[n - 1], atol=1e-9)
    np.testing.assert_allclose(nxt["coordinates"][1:], stride.coordinates[n:], atol=1e-12)
    # the stride itself: one-sided slopes at the join agree to O(h) (no kink)
    h = stride.t[1] - stride.t[0]
    left = (stride.coordinates[n - 1] - stride.coordinates[n - 2]) / h
    right = (stride.coordinates[n] - stride.coordinates[n - 1]) / h
    scale = np.abs(stride.coordinate_accelerations).max()
    assert np.abs(left - right).max() < 2 * scale * h
    # periodic: the stride ends in the first pose advanced by 2 L
    np.testing.assert_allclose(stride.coordinates[-1], step["coordinates"][0] + 2 * L * mirror_matrix()[1],
                               atol=1e-12)


def test_a_non_symmetric_step_jumps_by_its_symmetry_residual(problem):
    arrays = dict(symmetric_step(problem, seed=2))
    L = problem.gait_params.step_length
    arrays["coordinates"] = arrays["coordinates"].copy()
    arrays["coordinates"][:, DOF_NAMES.index("knee_angle_r")] += np.linspace(0.0, 0.1, N_SAMPLES)
    arrays.pop("q")
    dc, _ = symmetry_residual(arrays, L, model=problem.model)
    stride = build_strides(arrays, step_length=L, model=problem.model)
    n = N_SAMPLES
    jump = stride.coordinates[n - 1] - mirror_coordinates(arrays["coordinates"][0], L)
    np.testing.assert_allclose(jump, dc, atol=1e-12)
    assert abs(dc[DOF_NAMES.index("knee_angle_r")] - 0.1) < 1e-12


def test_mirroring_twice_advances_by_two_steps(problem, step):
    L = problem.gait_params.step_length
    twice = mirror_step(mirror_step(step, L, model=problem.model), L, model=problem.model)
    S, e = mirror_matrix()
    np.testing.assert_allclose(twice["coordinates"], step["coordinates"] + 2 * L * e, atol=1e-12)
    np.testing.assert_allclose(twice["tau"], step["tau"], atol=1e-8)
    np.testing.assert_allclose(twice["v"], step["v"], atol=1e-9)
    for side in ("grf_left", "grf_right"):
        np.testing.assert_allclose(twice[side], shift_wrench(step[side], 2 * L), atol=1e-9)
    np.testing.assert_allclose(twice["zmp"], step["zmp"] + [2 * L, 0, 0], atol=1e-12)
    # the wrench rules: reflection is an involution commuting with shifts along x
    w = np.random.default_rng(0).normal(size=(5, 6))
    np.testing.assert_allclose(reflect_wrench(reflect_wrench(w, 0.3), 0.4), shift_wrench(w, 0.7), atol=1e-12)
    p = np.random.default_rng(1).normal(size=(5, 3))
    np.testing.assert_allclose(reflect_point(reflect_point(p, 0.3), 0.4), p + [0.7, 0, 0], atol=1e-15)


def test_reflected_wrench_is_that_of_the_reflected_forces():
    """n_O' = -M n_O: the moment of the reflected force system, summed point by point."""
    rng = np.random.default_rng(3)
    points, forces = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
    wrench = np.r_[forces.sum(0), np.cross(points, forces).sum(0)]
    L = 0.6
    p2 = points @ REFLECTION + [L, 0, 0]
    f2 = forces @ REFLECTION
    expected = np.r_[f2.sum(0), np.cross(p2, f2).sum(0)]
    np.testing.assert_allclose(reflect_wrench(wrench, L), expected, atol=1e-12)


def test_vertical_impulse_over_the_stride_is_body_weight_times_time(problem):
    """Impulse = weight x time: for a symmetric step the COM's vertical velocity is the same at both
    heel strikes, so each step's vertical impulse is m g T and the stride's is twice the step's, up to
    the join term of the trapezoid rule (the join keeps the ending step's sample, where the force
    jumps at heel strike: the paper's impact discontinuity)."""
    step = symmetric_step(problem, seed=1, n_samples=201)
    stride = build_strides(step, 2, step_length=problem.gait_params.step_length, model=problem.model)
    fz_step = step["grf_left"][:, 2] + step["grf_right"][:, 2]
    fz = stride.grf_left[:, 2] + stride.grf_right[:, 2]
    T, h = step["t"][-1], step["t"][1] - step["t"][0]
    weight = problem.body_weight
    impulse_step = np.trapezoid(fz_step, step["t"])
    np.testing.assert_allclose(impulse_step, weight * T, rtol=1e-4)
    jump = fz_step[-1] - fz_step[0]
    assert abs(jump) > 10.0  # the accelerations are not symmetric (Eq. 33 constrains c and c' only)
    for n_steps in (2, 4):
        part = stride.t <= n_steps * T + 1e-12
        impulse = np.trapezoid(fz[part], stride.t[part])
        # exactly the steps' impulses plus, per join, h/2 (Fz(T) - Fz(0))
        np.testing.assert_allclose(impulse, n_steps * impulse_step + (n_steps - 1) * h / 2 * jump, rtol=1e-12)
        assert abs(impulse - n_steps * weight * T) <= (n_steps - 1) * h / 2 * abs(jump) + 1e-4 * n_steps * weight * T
    # each later step alone, completed by its own first sample Fz(0) (dropped at the join): the step's impulse
    for j in (1, 2, 3):
        idx = np.flatnonzero(stride.step_index == j)
        own = np.trapezoid(fz[idx], stride.t[idx]) + h / 2 * (fz_step[0] + fz[idx[0]])
        np.testing.assert_allclose(own, impulse_step, rtol=1e-12)
    assert np.all(stride.grf_left[:, 2] >= 0) and np.all(stride.grf_right[:, 2] >= 0)


def test_stride_from_a_saved_result(tmp_path, problem, step):
    from gaitkit.outputs.results import WalkResult, save_result

    summary = {"success": False, "inputs": {"gait": {"speed": problem.gait_params.speed,
                                                     "step_length": problem.gait_params.step_length,
                                                     "alpha": 0.2, "beta": 0.5}}}
    save_result(WalkResult(summary=summary, arrays=step), tmp_path / "res")
    stride = stride_from_result(tmp_path / "res", n_strides=2)
    assert stride.n_strides == 2 and stride.t.size == 4 * (N_SAMPLES - 1) + 1
    assert stride.step_length == problem.gait_params.step_length
    bad = dict(summary, inputs={"gait": dict(summary["inputs"]["gait"], speed=1.0)})
    save_result(WalkResult(summary=bad, arrays=step), tmp_path / "bad")
    with pytest.raises(ValueError, match="lasts"):
        stride_from_result(tmp_path / "bad")


def test_gait_events_follow_alpha_beta_and_mirror():
    gait = {"speed": 1.2, "step_length": 0.6, "alpha": 0.2, "beta": 0.5}
    ev = gait_events({"inputs": {"gait": gait}})
    T = 0.5
    assert ev.left["heel_strike"] == pytest.approx((0.0, 2 * T))
    assert ev.left["foot_flat"] == pytest.approx((0.2 * T,))
    assert ev.right["toe_off"] == pytest.approx((0.2 * T,))
    assert ev.left["heel_off"] == pytest.approx((0.2 * T + 0.5 * 0.8 * T,))
    assert ev.right["heel_strike"] == pytest.approx((T,))
    # the second step mirrors the first: right events = left events delayed by T
    for name in ("foot_flat", "heel_off"):
        assert ev.right[name][0] == pytest.approx(ev.left[name][0] + T)
    assert ev.left["toe_off"][0] == pytest.approx(ev.right["toe_off"][0] + T)
    # stance = (1 + alpha) / 2 of the stride, double support alpha in total
    assert ev.percent(ev.left["toe_off"][0]) == pytest.approx(60.0)
    stance_r = (ev.right["toe_off"][0] + 2 * T) - ev.right["heel_strike"][0]
    assert stance_r == pytest.approx(0.6 * 2 * T)
    times = [r[0] for r in ev.rows()]
    assert times == sorted(times) and len(times) == 9
    two = gait_events(gait, n_strides=2)
    assert two.left["heel_strike"] == pytest.approx((0.0, 1.0, 2.0))
    assert len(two.rows()) == 17
    with pytest.raises(ValueError, match="alpha"):
        gait_events({"speed": 1.2, "step_length": 0.6, "beta": 0.5})


def test_bad_input_is_refused(step):
    arrays = {k: v for k, v in step.items() if k not in ("tau", "zmp")}
    with pytest.raises(ValueError, match="tau, zmp"):
        build_strides(arrays)
    with pytest.raises(ValueError, match="positive integer"):
        build_strides(step, 0)
    short = dict(step, grf_left=step["grf_left"][:-1])
    with pytest.raises(ValueError, match="grf_left must have shape"):
        build_strides(short)
    late = dict(step, t=step["t"] + 0.1)
    with pytest.raises(ValueError, match="start at 0"):
        build_strides(late)
    with pytest.raises(ValueError, match="step_length"):
        build_strides(step, step_length=-0.6)
    nan = dict(step, v=np.where(np.arange(55) == 3, np.nan, step["v"]))
    with pytest.raises(ValueError, match="non-finite"):
        build_strides(nan)
    # the ZMP alone may be NaN (none exists without vertical ground force: an interrupted solve's
    # best iterate), and stays NaN in both steps; an infinite one is still refused
    gap = dict(step, zmp=step["zmp"].copy())
    gap["zmp"][3] = np.nan
    strides = build_strides(gap, 1)
    assert np.isnan(strides.zmp).any(axis=1).sum() == 2 and np.isfinite(strides.coordinates).all()
    gap["zmp"][3] = np.inf
    with pytest.raises(ValueError, match="zmp holds non-finite"):
        build_strides(gap)
