"""Passive joint moments (Riener & Edrich 1999): derivatives, coupling structure, and their place
in the walking problem (effort and torque limits on the active part) and in the audit."""

import numpy as np
import pytest

from gaitkit.model.dofs import BODY_DOF_NAMES, DOF_NAMES
from gaitkit.model.passive import PASSIVE_MODELS, passive_moments
from gaitkit.walking.gait import GaitParameters
from gaitkit.walking.problem import WalkingProblem, WalkingSettings

LEG = ("hip_flexion", "knee_angle", "ankle_angle")


def _posture(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    c = 0.1 * rng.standard_normal(len(DOF_NAMES))
    for side in "rl":  # inside the joint ranges: hip 0-40 deg, knee 5-60 deg, ankle -25..15 deg
        c[DOF_NAMES.index(f"hip_flexion_{side}")] = np.radians(rng.uniform(-20, 40))
        c[DOF_NAMES.index(f"knee_angle_{side}")] = np.radians(rng.uniform(5, 60))
        c[DOF_NAMES.index(f"ankle_angle_{side}")] = np.radians(rng.uniform(-25, 15))
    return c


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_passive_jacobian_matches_finite_differences(seed):
    c = _posture(seed)
    tau, jac = passive_moments(c)
    h = 1e-6
    fd = np.stack([(passive_moments(c + h * e)[0] - passive_moments(c - h * e)[0]) / (2 * h)
                   for e in np.eye(c.size)], axis=1)
    np.testing.assert_allclose(jac, fd, rtol=1e-6, atol=1e-6)
    assert np.abs(jac).max() > 1.0  # not a vacuous comparison


def test_passive_moments_act_only_where_the_fits_apply_and_with_their_coupling():
    c = _posture(4)
    tau, jac = passive_moments(c)
    covered = [DOF_NAMES.index(f"{j}_{s}") for s in "rl" for j in LEG]
    others = np.setdiff1d(np.arange(c.size), covered)
    assert np.all(tau[others] == 0) and np.all(jac[others] == 0) and np.all(jac[:, others] == 0)
    assert np.all(tau[covered] != 0)
    for s, o in (("r", "l"), ("l", "r")):  # no coupling across the legs
        rows = [DOF_NAMES.index(f"{j}_{s}") for j in LEG]
        cols = [DOF_NAMES.index(f"{j}_{o}") for j in LEG]
        assert np.all(jac[np.ix_(rows, cols)] == 0)
    # the hip's fit has no ankle term (the ankle's muscles do not cross the hip)
    assert jac[DOF_NAMES.index("hip_flexion_r"), DOF_NAMES.index("ankle_angle_r")] == 0
    # the two legs' moments are the same functions of their own angles (signs as in OpenSim, both sides)
    m = c.copy()
    for j in LEG:
        m[DOF_NAMES.index(f"{j}_l")] = c[DOF_NAMES.index(f"{j}_r")]
    t2, _ = passive_moments(m)
    for j in LEG:
        assert t2[DOF_NAMES.index(f"{j}_l")] == pytest.approx(t2[DOF_NAMES.index(f"{j}_r")], rel=1e-14)


def test_passive_moments_resist_the_ends_of_the_ranges():
    # stretched structures push back: a stiff extension wall at the knee, the hip pulled to
    # flexion when extended, the ankle to plantarflexion when dorsiflexed (knee straight)
    def moment(name, deg, **others):
        c = np.zeros(len(DOF_NAMES))
        c[DOF_NAMES.index(name)] = np.radians(deg)
        for n, v in others.items():
            c[DOF_NAMES.index(n)] = np.radians(v)
        return passive_moments(c)[0][DOF_NAMES.index(name)]

    assert moment("knee_angle_r", 0.0) > 5 and moment("knee_angle_r", 120.0) < -5
    assert moment("hip_flexion_r", -30.0) > 10 and moment("hip_flexion_r", 90.0, knee_angle_r=60.0) < 0
    assert moment("ankle_angle_r", 20.0) < -10 and moment("ankle_angle_r", -50.0) > 0
    # and each moment falls as its own joint moves towards flexion/dorsiflexion (a spring, not a motor)
    for name, lo, hi in (("hip_flexion_r", -30, 90), ("knee_angle_r", 0, 120), ("ankle_angle_r", -50, 20)):
        vals = [moment(name, d) for d in np.linspace(lo, hi, 40)]
        assert np.all(np.diff(vals) < 0), name


def test_the_physical_formulation_takes_passive_moments_and_the_paper_none():
    assert WalkingSettings().passive_moments == "riener1999"
    assert WalkingSettings(formulation="paper").passive_moments == "none"  # as published
    assert WalkingSettings(passive_moments="none").passive_moments == "none"


def test_unknown_passive_model_is_refused_with_its_name():
    with pytest.raises(ValueError, match="'elastic'.*none, riener1999"):
        WalkingSettings(passive_moments="elastic")
    assert PASSIVE_MODELS == ("none", "riener1999")
    from gaitkit.model.passive import PASSIVE_SOURCES
    from gaitkit.sources import SOURCES

    assert set(PASSIVE_SOURCES) == set(PASSIVE_MODELS)
    assert all(key in SOURCES for keys in PASSIVE_SOURCES.values() for key in keys)


@pytest.fixture(scope="module")
def problems():
    small = dict(formulation="physical", control_points=6, nodes_per_interval=2)
    return (WalkingProblem(GaitParameters(), WalkingSettings(**small, passive_moments="none")),
            WalkingProblem(GaitParameters(), WalkingSettings(**small, passive_moments="riener1999")))


def test_the_effort_and_torque_rows_take_the_active_part(problems):
    plain, passive = problems
    rng = np.random.default_rng(5)
    x = np.clip(plain.initial_guess() + 0.02 * rng.standard_normal(plain.n), plain.x_lower, plain.x_upper)
    rows = [i for i, lab in enumerate(plain.constraint_labels) if lab.startswith("torque@")]
    assert [passive.constraint_labels[i] for i in rows] == [plain.constraint_labels[i] for i in rows]
    c0, c1 = plain.constraints(x)[rows], passive.constraints(x)[rows]
    P = plain.control_points(x)
    coords = plain.B0 @ P
    expected = []
    for k in range(len(plain.t_nodes)):
        expected.append(passive_moments(coords[k])[0][6:] / plain.tau_max)
    np.testing.assert_allclose(c0 - c1, np.concatenate(expected), rtol=1e-10, atol=1e-12)
    assert np.abs(c0 - c1).max() > 1e-3
    # the effort residual is the same active torque, weighted
    r0, r1 = plain.objective_residual(x)[0], passive.objective_residual(x)[0]
    assert not np.allclose(r0, r1)
    # other rows unchanged
    others = np.setdiff1d(np.arange(plain.m), rows)
    np.testing.assert_array_equal(plain.constraints(x)[others], passive.constraints(x)[others])


def test_passive_problem_derivatives_match_finite_differences(problems):
    p = problems[1]
    rng = np.random.default_rng(6)
    x = np.clip(p.initial_guess() + 0.02 * rng.standard_normal(p.n), p.x_lower, p.x_upper)
    ev = p.evaluate(x)
    rows = np.array([i for i, lab in enumerate(p.constraint_labels) if lab.startswith("torque@")])
    h = 1e-6
    fd_c = np.empty((rows.size, p.n))
    fd_r = np.empty((ev.residual.size, p.n))
    for j in range(p.n):
        e = np.zeros(p.n)
        e[j] = h
        fd_c[:, j] = (p.constraints(x + e)[rows] - p.constraints(x - e)[rows]) / (2 * h)
        fd_r[:, j] = (p.objective_residual(x + e)[0] - p.objective_residual(x - e)[0]) / (2 * h)
    ev = p.evaluate(x)
    np.testing.assert_allclose(ev.constraints_jacobian[rows], fd_c, atol=1e-5 * max(1.0, np.abs(fd_c).max()), rtol=0)
    np.testing.assert_allclose(ev.residual_jacobian, fd_r, atol=1e-5 * max(1.0, np.abs(fd_r).max()), rtol=0)


def test_the_audit_limits_the_active_torque(problems, monkeypatch):
    import gaitkit.walking.audit as audit

    plain, passive = problems
    x = plain.initial_guess()
    a0 = {c["name"]: c for c in audit.audit_step(plain, x)["checks"]}
    # a passive model with a huge moment at one knee: the audit's worst active torque is there
    big = np.zeros(len(DOF_NAMES))
    big[DOF_NAMES.index("knee_angle_r")] = -1e6
    monkeypatch.setattr(passive, "passive_body_torques", lambda c: (big[6:], np.zeros((big.size - 6, big.size))))
    a1 = {c["name"]: c for c in audit.audit_step(passive, x)["checks"]}
    assert a1["torque_ratio"]["where"][0] == "knee_angle_r"
    knee_max = passive.tau_max[BODY_DOF_NAMES.index("knee_angle_r")]
    # 1e6 N m dominates: within the plain audit's worst ratio of the knee's own torque
    assert abs(a1["torque_ratio"]["value"] - 1e6 / knee_max) <= a0["torque_ratio"]["value"] * 1.0001
    assert a1["torque_ratio"]["value"] > 5 * a0["torque_ratio"]["value"]
    monkeypatch.setattr(passive, "passive_body_torques", lambda c: (np.zeros(big.size - 6), None))
    a2 = {c["name"]: c for c in audit.audit_step(passive, x)["checks"]}
    assert a2 == a0  # a zero passive model audits as the plain problem
    for name in a0:  # everything else is the same motion's
        if name != "torque_ratio":
            assert a0[name]["value"] == a1[name]["value"], name


def test_the_trajectory_carries_the_passive_part_of_the_net_moments(problems):
    from gaitkit.walking.output import sample_trajectory

    plain, passive = problems
    x = plain.initial_guess()
    a0, a1 = sample_trajectory(plain, x, 11), sample_trajectory(passive, x, 11)
    np.testing.assert_array_equal(a0["tau"], a1["tau"])  # the net moments are the motion's
    assert np.all(a0["tau_passive"] == 0)
    for k in range(11):
        want = np.zeros(passive.model.nv)
        want[passive.body_v] = passive_moments(a1["coordinates"][k])[0][6:]
        np.testing.assert_allclose(a1["tau_passive"][k], want, rtol=1e-14, atol=0)
    assert np.abs(a1["tau_passive"]).max() > 1.0
