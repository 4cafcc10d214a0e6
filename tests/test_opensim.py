"""The OpenSim round trip with the real OpenSim: gaitkit55.osim, the stride files, inverse dynamics.

Every check here runs OpenSim itself (``pip install "gaitkit[opensim]"``; the ``test`` extra
installs it) on a small synthetic step (no solve): the step's torques and ground reactions come
from gaitkit's two-step algorithm, so OpenSim must reproduce them whatever the motion.
"""

import json
import sys

import numpy as np
import pinocchio as pin
import pytest

osim = pytest.importorskip("opensim", reason='OpenSim is not installed (pip install "gaitkit[opensim]")')

from gaitkit.cli import main  # noqa: E402
from gaitkit.model.dofs import DOF_NAMES, DOF_TABLE, DOFS  # noqa: E402
from gaitkit.outputs.export import (COORDINATES_MOT, FOOT_BODIES, GRF_MOT, GRF_XML, ID_RESULT_STO, ID_SETUP_XML,  # noqa: E402
                            MARKERS_TRC, RAJAGOPAL_COORDINATES, RAJAGOPAL_MOT, TRC_MARKERS, export_result,
                            read_mot, to_opensim)
from gaitkit.model.pinocchio_model import create_data  # noqa: E402
from gaitkit.outputs.osim import (GRAVITY, OSIM_FILE, WORLD_TO_OPENSIM, add_external_loads, forward_kinematics,  # noqa: E402
                          inverse_dynamics)
from gaitkit.outputs.results import WalkResult, save_result  # noqa: E402
from gaitkit.outputs.stride import stride_from_result  # noqa: E402
from gaitkit.walking.problem import WalkingProblem, WalkingSettings  # noqa: E402
from _helpers import summary_of, symmetric_step  # noqa: E402

N_SAMPLES = 41
HEIGHT, MASS = 1.85, 82.0  # not the reference subject: the model must be scaled


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # OpenSim tools write their logs into the working directory


@pytest.fixture(scope="module")
def problem():
    return WalkingProblem(settings=WalkingSettings(formulation="paper", height=HEIGHT, mass=MASS))


@pytest.fixture(scope="module")
def result_dir(tmp_path_factory, problem):
    d = tmp_path_factory.mktemp("osim") / "result"
    save_result(WalkResult(summary=summary_of(problem, True), arrays=symmetric_step(problem, n_samples=N_SAMPLES)), d)
    export_result(d, "osim")
    return d


@pytest.fixture(scope="module")
def stride(problem, result_dir):
    return stride_from_result(result_dir, model=problem.model)


def _model(result_dir, loads: bool = False):
    model = osim.Model(str(result_dir / OSIM_FILE))
    keep = add_external_loads(model, result_dir / GRF_XML) if loads else None
    return model, keep


def _vec(v):
    return np.array([v.get(i) for i in range(3)])


# --------------------------------------------------------------------------- the model
def test_osim_bodies_have_the_urdf_masses_coms_and_inertias(result_dir, problem):
    model, _ = _model(result_dir)
    model.initSystem()
    pm = problem.model
    bodies = model.getBodySet()
    assert bodies.getSize() == len(problem.skeleton.bodies)
    assert sum(bodies.get(i).getMass() for i in range(bodies.getSize())) == pytest.approx(MASS, rel=1e-12)
    P = WORLD_TO_OPENSIM
    for name in problem.skeleton.bodies:
        body = bodies.get(name)
        # the URDF's inertia as Pinocchio loaded it: the body link sits at its joint's origin
        inertia = pm.inertias[pm.frames[pm.getFrameId(name)].parentJoint]
        assert body.getMass() == pytest.approx(inertia.mass, rel=1e-12), name
        np.testing.assert_allclose(P.T @ _vec(body.getMassCenter()), inertia.lever, atol=1e-12, err_msg=name)
        I = body.getInertia()
        moments, products = _vec(I.getMoments()), _vec(I.getProducts())
        I_os = np.diag(moments) + np.array([[0, products[0], products[1]], [products[0], 0, products[2]],
                                            [products[1], products[2], 0]])
        np.testing.assert_allclose(P.T @ I_os @ P, inertia.inertia, atol=1e-12, err_msg=name)
    assert _vec(model.getGravity()) == pytest.approx([0.0, -GRAVITY, 0.0])
    assert np.allclose(pm.gravity.linear, [0.0, 0.0, -GRAVITY])


def test_osim_coordinates_carry_gaitkits_names_ranges_and_defaults(result_dir, problem):
    model, _ = _model(result_dir)
    cs = model.getCoordinateSet()
    assert sorted(cs.get(i).getName() for i in range(cs.getSize())) == sorted(DOF_NAMES)
    for d in DOF_TABLE:
        c = cs.get(d.name)
        if d.kind == "rotation":
            assert (c.getRangeMin(), c.getRangeMax()) == pytest.approx((d.lower, d.upper)), d.name
            assert c.getMotionType() == osim.Coordinate.Rotational
        else:
            assert c.getMotionType() == osim.Coordinate.Translational
        expected = problem.skeleton.pelvis_height if d.name == "pelvis_ty" else d.neutral
        assert c.getDefaultValue() == pytest.approx(expected), d.name
    markers = model.getMarkerSet()
    assert {markers.get(i).getName() for i in range(markers.getSize())} >= set(TRC_MARKERS)
    # the default pose stands on the ground: the soles at height 0
    state = model.initSystem()
    model.realizePosition(state)
    for name in ("heel_r", "ball_l"):
        assert markers.get(name).getLocationInGround(state).get(1) == pytest.approx(0.0, abs=1e-12)
    header = (result_dir / OSIM_FILE).read_text().splitlines()[1]
    assert "gaitkit_converged=yes" in header and f"stature {HEIGHT:g} m" in header


# --------------------------------------------------------------------------- kinematics
def test_stride_plays_in_opensim_with_pinocchios_kinematics(result_dir, problem, stride):
    """Every coordinate of the .mot is a model coordinate; OpenSim's forward kinematics of the file's
    values puts every body frame, marker (foot points, joint centres) and the hands' tips where
    Pinocchio puts them, at every sample, within 1 mm (in fact to the file's 10 digits)."""
    model, _ = _model(result_dir)
    table = osim.TimeSeriesTable(str(result_dir / COORDINATES_MOT))
    labels = list(table.getColumnLabels())
    cs = model.getCoordinateSet()
    assert labels == list(DOF_NAMES) and all(cs.contains(name) for name in labels)
    assert table.getTableMetaDataAsString("inDegrees") == "yes"
    values = np.column_stack([table.getDependentColumn(n).to_numpy() for n in labels])
    rotational = np.array([cs.get(n).getMotionType() == osim.Coordinate.Rotational for n in labels])
    c = np.where(rotational, np.radians(values), values)
    assert table.getNumRows() == stride.t.size
    # OpenSim's Storage reads it too (what its tools use)
    assert osim.Storage(str(result_dir / COORDINATES_MOT)).getSize() == stride.t.size

    L18 = next(p.length for p in problem.skeleton.pieces if p.link == "L18")
    tips = {f"hand_tip_{s}": (f"hand_{s}", np.array([0.0, 0.0, -L18])) for s in "rl"}
    fk = forward_kinematics(model, c, points=tips)
    pm, data = problem.model, create_data(problem.model)
    worst = {"position": 0.0, "rotation": 0.0}
    for k in range(stride.t.size):
        pin.framesForwardKinematics(pm, data, stride.q[k])
        for key, value in fk.items():
            kind, name = key.split(":") if ":" in key else ("tip", key)
            if kind == "tip":
                body, offset = tips[name]
                M = data.oMf[pm.getFrameId(body)]
                expected = M.translation + M.rotation @ offset
            else:
                M = data.oMf[pm.getFrameId(name)]
                expected = M.rotation if kind == "rotation" else M.translation
            err = float(np.abs(value[k] - expected).max())
            worst["rotation" if kind == "rotation" else "position"] = max(
                worst["rotation" if kind == "rotation" else "position"], err)
    assert {k.split(":")[0] for k in fk} == {"body", "rotation", "marker", "hand_tip_r", "hand_tip_l"}
    assert worst["position"] < 1e-3, worst  # the requirement: 1 mm
    assert worst["position"] < 1e-6 and worst["rotation"] < 1e-7, worst  # what the 10 digits give


def test_trc_is_read_by_opensim_and_matches_the_models_markers(result_dir, stride):
    table = osim.TimeSeriesTableVec3(str(result_dir / MARKERS_TRC))  # OpenSim's TRCFileAdapter
    assert list(table.getColumnLabels()) == list(TRC_MARKERS)
    assert table.getNumRows() == stride.t.size
    assert table.getTableMetaDataAsString("Units") == "m"
    assert "gaitkit_converged=yes" in table.getTableMetaDataAsString("header").split("\t")
    times = np.array(table.getIndependentColumn())
    np.testing.assert_allclose(times, stride.t, atol=1e-9)
    # the same points as the OpenSim model's markers under the .mot's coordinates (independent path:
    # the .trc is from Pinocchio, this from OpenSim)
    model, _ = _model(result_dir)
    fk = forward_kinematics(model, stride.coordinates)
    for name in TRC_MARKERS:
        col = table.getDependentColumn(name)
        xyz = np.array([[col[i].get(j) for j in range(3)] for i in range(col.size())])
        np.testing.assert_allclose(xyz, to_opensim(fk[f"marker:{name}"]), atol=1e-8, err_msg=name)


# --------------------------------------------------------------------------- dynamics
def _opensim_torques(result_dir, stride, loads=True):
    model, keep = _model(result_dir, loads=loads)
    tau = inverse_dynamics(model, stride.t, stride.coordinates, stride.coordinate_rates,
                           stride.coordinate_accelerations)
    del keep
    return tau


def _agreement(tau, stride, body_weight):
    ref = stride.tau_coordinates
    body = slice(6, None)
    per_dof = np.abs(tau - ref).max(axis=0)[body] / np.abs(ref).max(axis=0)[body]
    residual_force = np.abs(tau[:, 3:6]).max() / body_weight
    residual_moment = np.abs(tau[:, 0:3]).max()
    return per_dof, residual_force, residual_moment


def test_opensim_inverse_dynamics_reproduces_gaitkits_torques(result_dir, stride, problem):
    """OpenSim's InverseDynamicsSolver on gaitkit55.osim with the exported external loads (the .xml
    and .mot, four ExternalForces) and gaitkit's q, qdot, qddot: every joint torque within 1 % of
    that DOF's largest, pelvis residual forces within 1 % of body weight."""
    bw = MASS * GRAVITY
    tau = _opensim_torques(result_dir, stride)
    per_dof, res_f, res_m = _agreement(tau, stride, bw)
    worst = DOF_NAMES[6 + int(np.argmax(per_dof))]
    assert per_dof.max() <= 0.01, (worst, per_dof.max())
    assert res_f <= 0.01 and res_m <= 0.01 * bw * 1.0  # moments against BW x 1 m
    assert per_dof.max() < 1e-6 and res_f < 1e-8  # what it is: the files' 10 digits
    # the loads matter: without them the pelvis carries the body weight
    bare = _opensim_torques(result_dir, stride, loads=False)
    assert np.abs(bare[:, DOF_NAMES.index("pelvis_ty")]).max() > 0.5 * bw


def test_the_forefoot_load_acts_on_the_toes(result_dir, stride):
    """gaitkit puts the wrench of a toe support on the toes: the GRF file splits each foot's wrench
    between calcn and toes so, and applying it all on the calcaneus (OpenSim's usual one force per
    foot) would miss the MTP torque by far more than 1 %."""
    header, columns, data = read_mot(result_dir / GRF_MOT)
    col = {n: data[:, i] for i, n in enumerate(columns)}
    assert float(header["gaitkit_torque_residual"]) < 1e-8
    for s in "rl":
        for a in ("force_vx", "force_vy", "force_vz"):
            total = col[f"ground_{a[:5]}_{s}_{a[6:]}"]
            np.testing.assert_allclose(col[f"calcn_{s}_{a}"] + col[f"toes_{s}_{a}"], total, atol=1e-9)
        assert np.any(col[f"toes_{s}_force_vy"] > 100.0) and np.any(col[f"calcn_{s}_force_vy"] > 100.0)
    loads = osim.ExternalLoads(str(result_dir / GRF_XML), True)
    assert sorted(loads.get(i).get_applied_to_body() for i in range(loads.getSize())) == sorted(FOOT_BODIES)
    # the wrong attribution: everything on the calcaneus
    wrong = result_dir.parent / "calcn_only"
    wrong.mkdir(exist_ok=True)
    text = (result_dir / GRF_XML).read_text().replace("<applied_to_body>toes_", "<applied_to_body>calcn_")
    (wrong / GRF_XML).write_text(text.replace(f"<datafile>{GRF_MOT}", f"<datafile>../{result_dir.name}/{GRF_MOT}"))
    model = osim.Model(str(result_dir / OSIM_FILE))
    keep = add_external_loads(model, wrong / GRF_XML)
    tau = inverse_dynamics(model, stride.t, stride.coordinates, stride.coordinate_rates,
                           stride.coordinate_accelerations)
    del keep
    mtp = DOF_NAMES.index("mtp_angle_l")
    ref = stride.tau_coordinates[:, mtp]
    assert np.abs(tau[:, mtp] - ref).max() > 0.1 * np.abs(ref).max()


def test_inverse_dynamics_tool_runs_on_the_exported_setup(result_dir, stride, monkeypatch):
    """The file-based path a user runs: OpenSim's InverseDynamicsTool on stride_id_setup.xml (it
    splines the .mot's coordinates and differentiates them, so it only approximates gaitkit's
    accelerations: scripts/bench_opensim.py reports its agreement)."""
    monkeypatch.chdir(result_dir)  # the setup's paths are relative to the result directory
    tool = osim.InverseDynamicsTool(ID_SETUP_XML)
    assert tool.run()
    header, columns, data = read_mot(result_dir / ID_RESULT_STO)
    expected = [f"{d.name}_{'moment' if d.kind == 'rotation' else 'force'}" for d in DOF_TABLE]
    assert sorted(columns[1:]) == sorted(expected) and data.shape[0] == stride.t.size
    tau = np.column_stack([data[:, columns.index(n)] for n in expected])
    # away from the stride's ends and its heel strikes (where gaitkit's accelerations jump and the
    # tool's splines ring), the tool agrees with gaitkit too (measured: worst DOF 0.6 %, 0.3 % BW)
    away = np.ones(stride.t.size, dtype=bool)
    for j in np.flatnonzero(np.r_[True, np.diff(stride.step_index) != 0, True]):
        away[max(0, j - 5):j + 6] = False
    assert away.sum() > stride.t.size // 2
    ref = stride.tau_coordinates
    per_dof = np.abs(tau - ref)[away].max(axis=0)[6:] / np.abs(ref).max(axis=0)[6:]
    assert per_dof.max() < 0.02, DOF_NAMES[6 + int(np.argmax(per_dof))]
    assert np.abs(tau[away, 3:6]).max() < 0.01 * MASS * GRAVITY


# --------------------------------------------------------------------------- Rajagopal
def test_rajagopal_mot_holds_the_mapped_coordinates(result_dir, stride, problem):
    header, columns, data = read_mot(result_dir / RAJAGOPAL_MOT)
    assert columns == ["time"] + [n for n, _ in RAJAGOPAL_COORDINATES] and header["inDegrees"] == "yes"
    col = {n: data[:, i] for i, n in enumerate(columns)}
    for name, how in RAJAGOPAL_COORDINATES:
        if how == "copy" and DOFS[name].kind == "rotation":
            np.testing.assert_allclose(col[name], np.degrees(stride.coordinate(name)), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(col["knee_angle_l_beta"], col["knee_angle_l"])
    # the trunk angles rebuild the thorax's orientation relative to the pelvis (Pinocchio's), and the
    # arm angles the humerus's relative to the thorax: R_Z(ext) R_X(bend) R_Y(rot) in OpenSim axes
    pm, data_ = problem.model, create_data(problem.model)
    P = WORLD_TO_OPENSIM
    for k in range(0, stride.t.size, 7):
        pin.framesForwardKinematics(pm, data_, stride.q[k])
        R = {b: data_.oMf[pm.getFrameId(b)].rotation for b in ("pelvis", "thorax", "humerus_l")}
        for parent, child, names in (("pelvis", "thorax", ("lumbar_extension", "lumbar_bending", "lumbar_rotation")),
                                     ("thorax", "humerus_l", ("arm_flex_l", "arm_add_l", "arm_rot_l"))):
            rebuilt = np.eye(3)
            for n in names:
                rebuilt = rebuilt @ _rotation(P @ np.array(DOFS[n].axis), np.radians(col[n][k]))
            np.testing.assert_allclose(rebuilt, P @ R[parent].T @ R[child] @ P.T, atol=1e-8)
    assert not any(n.startswith(("thoracolumbar", "clavicle", "neck")) for n in columns)


def _rotation(axis, angle):
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


# --------------------------------------------------------------------------- bad input
@pytest.fixture
def fresh(tmp_path, result_dir):
    d = tmp_path / "r"
    d.mkdir()
    for name in ("result.json", "trajectory.npz"):
        (d / name).write_bytes((result_dir / name).read_bytes())
    return d


def test_cli_writes_the_osim_bundle_and_never_overwrites(fresh, capsys):
    assert main(["export", str(fresh), "--format", "osim"]) == 0
    out = capsys.readouterr().out
    assert f"wrote {fresh / OSIM_FILE}" in out and f"wrote {fresh / MARKERS_TRC}" in out
    (fresh / OSIM_FILE).write_text("mine")
    assert main(["export", str(fresh), "--format", "osim"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "gaitkit55.osim" in err and "--force" in err and "Traceback" not in err
    assert (fresh / OSIM_FILE).read_text() == "mine"
    assert main(["export", str(fresh), "--format", "osim", "--force"]) == 0
    assert (fresh / OSIM_FILE).read_text().startswith("<?xml")


def test_a_non_converged_result_needs_force_and_says_so(fresh, capsys):
    summary = json.loads((fresh / "result.json").read_text())
    summary.update(success=False, status="max_iterations")
    (fresh / "result.json").write_text(json.dumps(summary))
    assert main(["export", str(fresh), "--format", "osim"]) == 2
    err = capsys.readouterr().err
    assert "did not converge" in err and "--force" in err and "Traceback" not in err
    assert not (fresh / OSIM_FILE).exists()
    assert main(["export", str(fresh), "--format", "osim", "--force"]) == 0
    assert "gaitkit_converged=no" in (fresh / OSIM_FILE).read_text().splitlines()[1]
    assert "gaitkit_converged=no" in (fresh / GRF_XML).read_text()
    assert read_mot(fresh / COORDINATES_MOT)[0]["gaitkit_converged"] == "no"
    assert read_mot(fresh / RAJAGOPAL_MOT)[0]["gaitkit_converged"] == "no"
    trc = osim.TimeSeriesTableVec3(str(fresh / MARKERS_TRC))
    assert "gaitkit_converged=no" in trc.getTableMetaDataAsString("header").split("\t")


def test_a_result_without_ground_reactions_is_a_one_line_error(fresh, capsys):
    with np.load(fresh / "trajectory.npz") as npz:
        arrays = {k: npz[k] for k in npz.files if not k.startswith("grf_")}
    np.savez(fresh / "trajectory.npz", **arrays)
    assert main(["export", str(fresh), "--format", "osim"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no ground reaction columns" in err and "grf_left" in err
    assert not (fresh / OSIM_FILE).exists()


def test_missing_opensim_names_the_extra(fresh, capsys, monkeypatch):
    import gaitkit.outputs.osim as gosim

    monkeypatch.setitem(sys.modules, "opensim", None)  # import opensim -> ImportError
    monkeypatch.setattr(gosim, "_LOGGER_SET", False)
    assert main(["export", str(fresh), "--format", "osim"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and 'pip install "gaitkit[opensim]"' in err and "Traceback" not in err
    assert sorted(p.name for p in fresh.iterdir()) == ["result.json", "trajectory.npz"]  # nothing written


def test_a_backpack_result_is_refused_for_opensim(fresh, capsys):
    summary = json.loads((fresh / "result.json").read_text())
    summary["inputs"]["settings"] = {"backpack_kg": 9.0, "backpack_model": "point"}
    (fresh / "result.json").write_text(json.dumps(summary))
    assert main(["export", str(fresh), "--format", "osim"]) == 2
    assert "9 kg backpack" in capsys.readouterr().err


def test_per_foot_wrenches_off_the_zmp_are_reproduced_too(tmp_path, problem):
    """The physical formulation's double support gives each foot its own centre of pressure and free
    torque (not the ZMP): here a couple is moved from one foot to the other in double support (the
    resultant, so the motion's balance, is unchanged) and gaitkit's torques recomputed with
    gaitkit.dynamics.two_step.real_torques; OpenSim must follow."""
    from gaitkit.outputs.export import center_of_pressure
    from gaitkit.dynamics.two_step import real_torques

    arrays = symmetric_step(problem, n_samples=N_SAMPLES)
    model, data = problem.model, create_data(problem.model)
    moved = 0
    for k, t in enumerate(arrays["t"]):
        support = problem.gait.mode_at(t).support
        if len(support) != 2:
            continue
        fz = arrays["grf_left"][k, 2]
        couple = np.r_[0.0, 0.0, 0.0, 0.04 * fz, -0.03 * fz, 3.0]
        arrays["grf_left"][k] += couple
        arrays["grf_right"][k] -= couple
        fext = [(model.frames[model.getFrameId(f)].parentJoint, arrays[f"grf_{'left' if f[-1] == 'l' else 'right'}"][k])
                for f in support]
        arrays["tau"][k] = real_torques(model, data, arrays["q"][k], arrays["v"][k], arrays["a"][k], fext)
        moved += 1
    assert moved >= 3
    d = tmp_path / "resplit"
    save_result(WalkResult(summary=summary_of(problem, True), arrays=arrays), d)
    export_result(d, "osim")
    stride = stride_from_result(d, model=problem.model)
    cop, _, loaded = center_of_pressure(stride.grf_left)
    ds = loaded & (stride.grf_right[:, 2] > 1e-3)
    assert np.abs(cop[ds, :2] - stride.zmp[ds, :2]).max() > 0.01  # the feet's COPs are off the ZMP
    per_dof, res_f, _ = _agreement(_opensim_torques(d, stride), stride, MASS * GRAVITY)
    assert per_dof.max() <= 0.01 and res_f <= 0.01, (per_dof.max(), res_f)
    assert per_dof.max() < 1e-6


# --------------------------------------------------------------------------- C3D
def test_c3d_markers_read_back_by_an_independent_reader(fresh, problem):
    """Written with ezc3d, read with the pure-Python ``c3d`` package; the points are OpenSim's
    positions of the model's markers (gaitkit's world frame, Z up), to C3D's single precision."""
    pytest.importorskip("ezc3d", reason="the C3D export needs ezc3d (pip install \"gaitkit[c3d]\")")
    c3d = pytest.importorskip("c3d", reason="the C3D read-back needs the c3d package (pip install c3d)")
    from gaitkit.outputs.export import MARKERS_C3D

    export_result(fresh, "c3d")
    stride = stride_from_result(fresh, model=problem.model)
    with open(fresh / MARKERS_C3D, "rb") as fh, pytest.warns(UserWarning, match="analog"):
        reader = c3d.Reader(fh)
        labels = [str(s).strip() for s in reader.point_labels]
        frames = np.array([points[:, :3] for _, points, _ in reader.read_frames()])
        assert reader.get("POINT:UNITS").string_value.strip() == "m"
        assert reader.get("GAITKIT:CONVERGED").string_value.strip() == "yes"
        assert reader.point_rate == pytest.approx((stride.t.size - 1) / stride.t[-1])
    assert labels == list(TRC_MARKERS) and frames.shape == (stride.t.size, len(TRC_MARKERS), 3)
    export_result(fresh, "osim")
    model = osim.Model(str(fresh / OSIM_FILE))
    fk = forward_kinematics(model, stride.coordinates)
    for i, name in enumerate(TRC_MARKERS):
        np.testing.assert_allclose(frames[:, i], fk[f"marker:{name}"], atol=1e-6, err_msg=name)


def test_c3d_without_ezc3d_names_the_package(fresh, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "ezc3d", None)
    assert main(["export", str(fresh), "--format", "c3d"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "gaitkit[c3d]" in err and "Traceback" not in err


def test_a_load_held_at_zero_to_the_solvers_tolerance_is_unloaded_not_pulling():
    """A load pinned at zero (the striking foot at heel strike) ends within ~7 mN of zero on either
    side; it is written as unloaded. A real pull (1 N) still has no centre of pressure."""
    from gaitkit.outputs.export import FZ_UNLOADED, center_of_pressure

    w = np.zeros((3, 6))
    w[:, 2] = [-3.5e-3, 700.0, 5e-3]
    w[1, 3:5] = [0.1 * 700.0, -0.2 * 700.0]  # COP at (0.2, 0.1)
    cop, free, loaded = center_of_pressure(w)
    assert loaded.tolist() == [False, True, False] and np.allclose(cop[1, :2], [0.2, 0.1])
    assert np.all(free[[0, 2]] == 0.0) and FZ_UNLOADED > 7e-3
    w[0, 2] = -1.0
    with pytest.raises(ValueError, match="pulls the foot"):
        center_of_pressure(w)


def test_a_failing_export_writes_nothing(fresh):
    """Everything is computed before the first file is written: a foot the ground would pull (no
    centre of pressure) stops the export with nothing left behind."""
    with np.load(fresh / "trajectory.npz") as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays["grf_left"][3, 2] = -50.0
    np.savez(fresh / "trajectory.npz", **arrays)
    with pytest.raises(ValueError, match="pulls the foot"):
        export_result(fresh, "osim")
    assert sorted(p.name for p in fresh.iterdir()) == ["result.json", "trajectory.npz"]
