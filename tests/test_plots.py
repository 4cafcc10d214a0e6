"""Figures of a result: the zero-phase filter, non-blank PNGs, the NOT CONVERGED label, backpack figures.

The results are made here, fast, without a solve: the walking problem's own output sampler on the
paper's q = 0 start with some joint motion added, so that every curve has something to show.
"""

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from gaitkit.outputs.plots import (LABEL_RGB, NOT_CONVERGED, PLOT_FILES, load_result_data, lowpass,
                           plot_backpack_comparison, plot_result, spine_bending_by_load, spine_flexion,
                           zmp_polygon_distances)


# --------------------------------------------------------------------------- a result without a solve
def make_result(directory, *, success=True, backpack_kg=0.0, spine_deg=-3.0):
    """A result directory from the walking problem's sampler (not a solution: test data)."""
    from gaitkit.model.dofs import DOF_NAMES
    from gaitkit.walking.gait import GaitParameters
    from gaitkit.outputs.results import WalkResult, save_result
    from gaitkit.walking.output import sample_trajectory
    from gaitkit.walking.problem import WalkingProblem, WalkingSettings

    gait = GaitParameters()
    problem = WalkingProblem(gait, WalkingSettings(formulation="paper", backpack_kg=backpack_kg))
    P = problem.control_points(problem.initial_guess()).copy()
    s = np.linspace(0.0, 1.0, P.shape[0])

    def put(name, degrees):
        P[:, DOF_NAMES.index(name)] = np.radians(degrees)

    put("hip_flexion_r", -15 + 40 * s)
    put("hip_flexion_l", 25 - 40 * s)
    put("knee_angle_r", 5 + 60 * np.sin(np.pi * s) ** 2)
    put("knee_angle_l", 5 + 10 * np.sin(np.pi * s))
    put("ankle_angle_l", -5 + 10 * s)
    put("arm_flex_r", -15 + 30 * s)
    put("arm_flex_l", 15 - 30 * s)
    put("elbow_flex_r", 20 + 0 * s)
    put("elbow_flex_l", 20 + 0 * s)
    put("pelvis_rotation", 4 * np.sin(np.pi * s))
    put("lumbar_extension", spine_deg + 0 * s)
    x = np.clip(problem.reduce_x(P.reshape(-1)), problem.x_lower, problem.x_upper)
    arrays = sample_trajectory(problem, x)
    summary = {
        "inputs": {"gait": {"speed": gait.speed, "step_length": gait.step_length, "alpha": gait.alpha,
                            "beta": gait.beta, "step_width": gait.step_width},
                   "settings": {"backpack_kg": backpack_kg}, "duration_s": gait.duration,
                   "subject": {"height": problem.skeleton.height, "mass": problem.skeleton.mass}},
        "solver": {"name": "test"},
        "success": success, "status": "optimal" if success else "iteration limit",
        "message": "test data" if success else "test data: iteration limit reached",
        "iterations": 7, "wall_time_s": 1.25, "objective": float(problem.objective(x)),
        "max_violation": float(problem.violation(x).max()), "best_iterate": not success,
        "most_violated": problem.most_violated(x, 5),
    }
    save_result(WalkResult(summary, arrays), directory, force=True)
    return Path(directory)


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    base = tmp_path_factory.mktemp("results")
    return {"ok": make_result(base / "ok"), "failed": make_result(base / "failed", success=False)}


# --------------------------------------------------------------------------- pixel statistics
def pixels(path) -> np.ndarray:
    return np.asarray(Image.open(path).convert("RGB"), dtype=float) / 255.0


def label_pixels(img: np.ndarray) -> int:
    """Pixels of the label's pure red (no curve uses it)."""
    r, g, b = LABEL_RGB
    return int(np.sum((np.abs(img[..., 0] - r) < 0.06) & (img[..., 1] < 0.08) & (img[..., 2] < 0.08)))


def colour_pixels(img: np.ndarray, rgb, tol=0.08) -> int:
    return int(np.sum(np.all(np.abs(img - np.asarray(rgb)) < tol, axis=-1)))


def assert_not_blank(path):
    img = pixels(path)
    ink = np.any(img < 0.9, axis=-1).mean()
    assert img.shape[0] > 300 and img.shape[1] > 500, img.shape
    assert ink > 0.01, f"{path.name} looks blank: {ink:.3%} non-white pixels"
    assert img.std() > 0.05, f"{path.name} has almost no contrast"


# --------------------------------------------------------------------------- the filter
FS = 200.0


def _amplitude_phase(x, t, f):
    """Amplitude and phase of the f-Hz component of x over whole periods (least squares)."""
    A = np.stack([np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t)], axis=1)
    (a, b), *_ = np.linalg.lstsq(A, x, rcond=None)
    return float(np.hypot(a, b)), float(np.arctan2(b, a))


def test_filter_keeps_a_slow_sinusoid_in_phase_and_amplitude():
    t = np.arange(0.0, 1.0 + 1e-9, 1 / FS)  # one cycle, both ends (a stride: heel strike to heel strike)
    for f in (1.0, 3.0, 5.0):
        x = 2.0 * np.sin(2 * np.pi * f * t + 0.7)
        y = lowpass(x, 1 / FS)
        amp, phase = _amplitude_phase(y[:-1], t[:-1], f)
        # forward and backward: the Butterworth magnitude squared, 1 / (1 + (f / fc)^(2 n))
        assert amp == pytest.approx(2.0 / (1 + (f / 8.0) ** 8), rel=0.005), f
        assert amp == pytest.approx(2.0, rel=0.025), f
        assert phase == pytest.approx(0.7, abs=0.005), f  # zero phase: no lag


def test_filter_attenuates_a_fast_sinusoid_and_keeps_the_slow_part():
    t = np.arange(0.0, 1.0 + 1e-9, 1 / FS)
    slow, fast = np.sin(2 * np.pi * 2 * t), 0.5 * np.sin(2 * np.pi * 30 * t)
    signal = slow + fast
    kept = signal.copy()
    y = lowpass(signal, 1 / FS)
    amp_fast, _ = _amplitude_phase(y[:-1], t[:-1], 30.0)
    assert amp_fast < 0.01 * 0.5
    assert np.max(np.abs(y - slow)) < 0.02
    # the unfiltered input is not modified in place
    np.testing.assert_array_equal(signal, kept)
    # at the cutoff the forward-backward Butterworth passes |H|^2 = 1/2
    t8 = np.arange(0.0, 2.0 + 1e-9, 1 / FS)
    amp8, phase8 = _amplitude_phase(lowpass(np.sin(2 * np.pi * 8 * t8), 1 / FS)[:-1], t8[:-1], 8.0)
    assert amp8 == pytest.approx(0.5, abs=0.02) and phase8 == pytest.approx(0.0, abs=0.01)


def test_filter_handles_short_signals_and_columns():
    # 9 samples: shorter than filtfilt's own pad (15 for a 4th-order filter), which would refuse it
    x = np.full(9, 3.0)
    assert np.allclose(lowpass(x, 1 / FS), 3.0)
    assert np.allclose(lowpass(x, 1 / FS, periodic=False), 3.0)
    t = np.arange(0.0, 0.04 + 1e-9, 1 / FS)
    assert lowpass(np.sin(t), 1 / FS).shape == t.shape
    # columns are filtered independently, along axis 0 by default
    tt = np.arange(0.0, 1.0 + 1e-9, 1 / FS)
    X = np.stack([np.sin(2 * np.pi * 2 * tt), np.sin(2 * np.pi * 40 * tt)], axis=1)
    Y = lowpass(X, 1 / FS)
    assert Y.shape == X.shape
    assert np.max(np.abs(Y[:, 0] - X[:, 0])) < 0.02 and np.max(np.abs(Y[:, 1])) < 0.01
    # a periodic signal stays periodic: the last sample (same instant as the first) equals the first
    assert Y[-1, 0] == pytest.approx(Y[0, 0])
    # nothing to remove when the cutoff is above the Nyquist frequency
    assert np.array_equal(lowpass(X, 1 / 10.0), X)
    with pytest.raises(ValueError):
        lowpass(X, 0.0)


# --------------------------------------------------------------------------- the figures of a result
def test_plot_result_writes_the_figures(results):
    paths = plot_result(results["ok"])
    assert [p.name for p in paths] == list(PLOT_FILES)
    for p in paths:
        assert p.parent == results["ok"] / "plots" and p.is_file()
        assert_not_blank(p)
        assert label_pixels(pixels(p)) == 0, f"{p.name}: a converged result has no NOT CONVERGED label"
        assert Image.open(p).text.get("Description") == "converged"
    # the skeleton's sides are drawn in their URDF colours in the stick diagram
    stick = pixels(results["ok"] / "plots" / "stick_diagram.png")
    assert colour_pixels(stick, (0.25, 0.45, 0.80)) > 500 and colour_pixels(stick, (0.80, 0.30, 0.25)) > 500


def test_filtered_and_unfiltered_data_are_both_kept(results):
    plot_result(results["ok"])
    with np.load(results["ok"] / "plots" / "stride_data.npz") as z:
        tau, tau_f, t = z["tau"], z["tau_filtered"], z["t"]
        grf, grf_f = z["grf_left"], z["grf_left_filtered"]
    rd = load_result_data(results["ok"])
    first = rd.first_stride()
    assert np.array_equal(t, first["t"]) and t[-1] == pytest.approx(2 * rd.T)
    assert np.array_equal(tau, first["tau"]) and np.array_equal(grf, first["grf_left"])  # unfiltered, as built
    assert tau_f.shape == tau.shape and not np.allclose(tau_f, tau)
    # the filter removes the jumps at the contact changes, not the level: the means agree
    assert np.allclose(grf_f[:-1].mean(axis=0), grf[:-1].mean(axis=0), atol=1.0)
    # the step's own arrays are untouched
    with np.load(results["ok"] / "trajectory.npz") as z:
        assert np.array_equal(z["tau"], rd.step["tau"])


def test_every_figure_of_a_failed_result_says_not_converged(results):
    paths = plot_result(results["failed"])
    assert len(paths) == len(PLOT_FILES)
    for p in paths:
        assert_not_blank(p)
        assert label_pixels(pixels(p)) > 300, f"{p.name} lacks the red NOT CONVERGED label"
        assert NOT_CONVERGED in Image.open(p).text.get("Description", "")


def test_gait_events_and_zmp_support(results):
    rd = load_result_data(results["ok"])
    g = rd.gait
    assert rd.events["left"]["HS"][:2] == pytest.approx([0.0, 2 * g.duration])
    assert rd.events["left"]["FF"][0] == pytest.approx(g.t_foot_flat)
    assert rd.events["left"]["HO"][0] == pytest.approx(g.t_heel_off)
    assert rd.events["left"]["TO"][0] == pytest.approx(g.duration + g.t_foot_flat)
    dist, modes = zmp_polygon_distances(rd)
    assert len(dist) == len(rd.step["t"]) and modes[0] == "ds_start" and modes[-1] == "ds_end"
    # a ZMP moved to the middle of its support polygon is inside it
    from gaitkit.walking.gait import GaitModel

    gm = GaitModel(g, rd.skeleton, rd.trailing_contact)
    rd.step["zmp"] = rd.step["zmp"].copy()
    for k, name in enumerate(modes):
        rd.step["zmp"][k, :2] = gm.support_polygon(gm.modes[name]).mean(axis=0)
    assert np.all(zmp_polygon_distances(rd)[0] < 0)


# --------------------------------------------------------------------------- backpack comparison
def test_backpack_comparison(tmp_path):
    dirs = [make_result(tmp_path / "b40", backpack_kg=18.14, spine_deg=-6.0),
            make_result(tmp_path / "b20", backpack_kg=9.07, spine_deg=-3.0),
            make_result(tmp_path / "b80", backpack_kg=36.29, spine_deg=-12.0, success=False)]
    paths = plot_backpack_comparison(dirs, tmp_path / "cmp")
    assert [p.name for p in paths] == ["backpack_stick.png", "backpack_joint_angles.png", "backpack_grf.png",
                                       "backpack_torques.png", "backpack_spine_vs_load.png"]
    for p in paths:
        assert p.parent == tmp_path / "cmp"
        assert_not_blank(p)
        # one of the three did not converge: every comparison figure says so
        assert label_pixels(pixels(p)) > 300, p.name
    # the spine angle plotted against the load is the sum of the four spine joints' flexion
    flex = [spine_flexion(load_result_data(d, n_strides=1).strides).mean() for d in dirs]
    assert flex == pytest.approx([6.0, 3.0, 12.0], abs=1e-6)
    # the same figures, ordered by load, as the backpack example prints them
    rows = spine_bending_by_load(dirs)
    assert [r["backpack_kg"] for r in rows] == pytest.approx([9.07, 18.14, 36.29])
    assert [r["success"] for r in rows] == [True, True, False]
    assert [r["mean_deg"] for r in rows] == pytest.approx([3.0, 6.0, 12.0], abs=1e-6)
    assert [r["peak_deg"] for r in rows] == pytest.approx([3.0, 6.0, 12.0], abs=1e-6)
    with pytest.raises(ValueError):
        plot_backpack_comparison([], tmp_path / "none")
