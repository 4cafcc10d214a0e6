"""The science a sweep answers, from its summary table alone.

* Effort per distance (the effort of Eq. 26, without the acceleration regularisation, divided
  by the step length) over speed and step length: a contour plot per load and subject.
* For each speed, the step length that minimises effort per distance -- the step length the
  model predicts people choose -- refined by a parabola through the grid minimum and its two
  neighbours (``bracketed`` when the minimum is inside the grid; at an edge of the grid the
  grid value is reported and marked as not bracketed), with the power law ``L = a V^b`` fitted
  through the bracketed optima, drawn against the measured relation (:data:`MEASURED_RELATION`).
* Loads against the forward lean of the trunk, peak vertical ground force and effort.

Only converged cases enter the figures and fits; failed cases are marked.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np

#: Literature behind :data:`MEASURED_RELATION` (full citations; keys as in gaitkit.sources).
SOURCES = {
    "apa1984": (
        "Annals of Physiological Anthropology 3(4):291 (1984), J-STAGE article ahs1983/3/4/3_4_291: five men "
        "walking on a treadmill at several speeds; per its abstract, step length grew about as the square root "
        "of speed (and step duration fell as its reciprocal). The authors' names were not available to gaitkit."
    ),
    "sekiya1998": (
        "Sekiya N, Nagasaki H (1998). Reproducibility of the walking patterns of normal young adults: test-retest "
        "reliability of the walk ratio (step-length/step-rate). Gait Posture 7(3):225-227: the walk ratio "
        "(step length / cadence) stays constant over a wide range of speeds, which makes L proportional to V^0.5 "
        "(citation details not re-checked against the paper in this repository)."
    ),
    "rajagopal2016": (
        "Rajagopal et al. (2016), the measured walk shipped with gaitkit (gaitkit/data/reference/rajagopal2016_walk/"
        "meta.json): 1.253 m/s, stride 1.418 m, i.e. a step of 0.709 m; the anchor of the relation."
    ),
}
#: The measured speed-step-length relation of adults: ``L = L_REF (V / V_REF) ** EXPONENT``.
#: Exponent 0.5: apa1984 (treadmill) and the constant walk ratio of sekiya1998; anchored at the
#: shipped measured walk (rajagopal2016: V_REF = 1.253 m/s, L_REF = 1.418 m / 2).
MEASURED_RELATION = {"exponent": 0.5, "v_ref": 1.253, "l_ref": 1.418 / 2,
                     "sources": ("apa1984", "sekiya1998", "rajagopal2016"),
                     "label": "measured: L ∝ V^0.5 (apa1984, sekiya1998), through the Rajagopal 2016 walk"}

GROUP_KEYS = ("backpack_kg", "height", "mass")


def measured_step_length(speed) -> np.ndarray:
    r = MEASURED_RELATION
    return r["l_ref"] * (np.asarray(speed, dtype=float) / r["v_ref"]) ** r["exponent"]


def _converged(rows):
    return [r for r in rows if r.get("success") and r.get("effort_per_distance") is not None]


def groups(rows) -> dict:
    """Rows by (backpack, height, mass)."""
    out = defaultdict(list)
    for r in rows:
        out[tuple(r[k] for k in GROUP_KEYS)].append(r)
    return dict(sorted(out.items()))


def optimal_step_lengths(rows) -> list[dict]:
    """Per group and speed, the step length of least effort per distance among converged
    cases (parabolic refinement when bracketed by grid neighbours on both sides)."""
    found = []
    for key, grp in groups(rows).items():
        by_speed = defaultdict(list)
        for r in _converged(grp):
            by_speed[r["speed"]].append((r["step_length"], r["effort_per_distance"]))
        all_lengths = sorted({r["step_length"] for r in grp})
        for v, pts in sorted(by_speed.items()):
            if len(pts) < 2:  # one step length is no choice
                continue
            pts.sort()
            L = np.array([p[0] for p in pts])
            E = np.array([p[1] for p in pts])
            k = int(np.argmin(E))
            entry = {"backpack_kg": key[0], "height": key[1], "mass": key[2], "speed": v,
                     "step_length_grid": float(L[k]), "effort_min": float(E[k]), "n_converged": len(pts),
                     "bracketed": False, "step_length": float(L[k])}
            if 0 < k < len(L) - 1:
                # a neighbour missing from the converged set (a failed case) leaves a gap: still a bracket
                a, b, c = np.polyfit(L[k - 1:k + 2], E[k - 1:k + 2], 2)
                if a > 0:
                    vertex = -b / (2 * a)
                    if L[k - 1] <= vertex <= L[k + 1]:
                        entry.update(step_length=float(vertex), effort_min=float(np.polyval((a, b, c), vertex)),
                                     bracketed=True)
            entry["at_grid_edge"] = float(L[k]) in (all_lengths[0], all_lengths[-1])
            found.append(entry)
    return found


def fit_power_law(optima: list[dict]) -> dict | None:
    """``L = a V^b`` through the bracketed optima of one group (least squares in logs); None
    with fewer than two speeds."""
    pts = [(o["speed"], o["step_length"]) for o in optima if o["bracketed"]]
    if len(pts) < 2:
        return None
    V, L = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    b, log_a = np.polyfit(V, L, 1)
    resid = L - (log_a + b * V)
    return {"coefficient": float(math.exp(log_a)), "exponent": float(b), "speeds": len(pts),
            "rms_log_residual": float(np.sqrt(np.mean(resid ** 2)))}


def analyse(rows) -> dict:
    """Optimal step lengths and their power-law fit per group, with the measured relation."""
    optima = optimal_step_lengths(rows)
    fits = []
    for key in sorted({(o["backpack_kg"], o["height"], o["mass"]) for o in optima}):
        mine = [o for o in optima if (o["backpack_kg"], o["height"], o["mass"]) == key]
        fit = fit_power_law(mine)
        fits.append({"backpack_kg": key[0], "height": key[1], "mass": key[2], "fit": fit})
    return {"optimal_step_lengths": optima, "power_law_fits": fits,
            "measured_relation": {k: v for k, v in MEASURED_RELATION.items()},
            "sources": SOURCES, "cases": len(rows), "converged": len(_converged(rows)),
            "converged_failing_audit": sum(1 for r in _converged(rows) if r.get("audit_passed") is False)}


def format_analysis(result: dict) -> str:
    lines = [f"{result['converged']} of {result['cases']} cases converged"
             + (f", {result['converged_failing_audit']} of them failing the physics audit (their figures are "
                "those of an unphysical step)" if result.get("converged_failing_audit") else "")]
    for o in result["optimal_step_lengths"]:
        note = "" if o["bracketed"] else "  (at the grid's edge: not bracketed)" if o["at_grid_edge"] else \
            "  (grid minimum, not refined)"
        lines.append(f"  backpack {o['backpack_kg']:.1f} kg, V {o['speed']:.3f} m/s: least effort per distance at "
                     f"L = {o['step_length']:.3f} m ({o['effort_min']:.4g} s/m; measured relation "
                     f"{float(measured_step_length(o['speed'])):.3f} m){note}")
    r = MEASURED_RELATION
    for f in result["power_law_fits"]:
        fit = f["fit"]
        if fit is None:
            lines.append(f"  backpack {f['backpack_kg']:.1f} kg: fewer than two speeds with a bracketed optimum; "
                         "no exponent fitted")
        else:
            lines.append(f"  backpack {f['backpack_kg']:.1f} kg: fitted L = {fit['coefficient']:.3f} V^"
                         f"{fit['exponent']:.3f} over {fit['speeds']} speeds (measured exponent {r['exponent']}: "
                         f"{', '.join(r['sources'][:2])})")
    return "\n".join(lines)


# --------------------------------------------------------------------------------- figures
def _label(key) -> str:
    bp, h, m = key
    return f"backpack {bp:.1f} kg, {h:.2f} m, {m:.1f} kg"


def _figure(**kwargs):
    """A matplotlib figure outside pyplot: no global backend or figure state is touched (a
    caller's interactive session keeps its backend), and nothing to close."""
    from matplotlib.figure import Figure

    return Figure(**kwargs)


def fig_effort_contour(rows, path: Path) -> Path | None:
    grps = [(k, g) for k, g in groups(rows).items()
            if len({r["speed"] for r in g}) >= 2 and len({r["step_length"] for r in g}) >= 2]
    if not grps:
        return None
    grps = grps[:4]
    fig = _figure(figsize=(5.2 * len(grps), 4.4))
    axes = fig.subplots(1, len(grps), squeeze=False)
    optima = optimal_step_lengths(rows)
    for ax, (key, grp) in zip(axes[0], grps):
        V = sorted({r["speed"] for r in grp})
        L = sorted({r["step_length"] for r in grp})
        Z = np.full((len(L), len(V)), np.nan)
        for r in _converged(grp):
            Z[L.index(r["step_length"]), V.index(r["speed"])] = r["effort_per_distance"]
        if np.isfinite(Z).sum() >= 3:
            cs = ax.contourf(V, L, np.ma.masked_invalid(Z), levels=12, cmap="viridis")
            fig.colorbar(cs, ax=ax, label="effort per distance (s/m)")
        ok = _converged(grp)
        bad = [r for r in grp if r not in ok]
        ax.plot([r["speed"] for r in ok], [r["step_length"] for r in ok], "k.", ms=3, label="converged")
        if bad:
            ax.plot([r["speed"] for r in bad], [r["step_length"] for r in bad], "rx", ms=6, label="not converged")
        mine = [o for o in optima if (o["backpack_kg"], o["height"], o["mass"]) == key]
        if mine:
            ax.plot([o["speed"] for o in mine], [o["step_length"] for o in mine], "w-o", ms=4, lw=1.5,
                    label="least effort per distance")
        vv = np.linspace(min(V), max(V), 50)
        ax.plot(vv, measured_step_length(vv), "--", color="orange", lw=1.5, label="measured relation")
        ax.set_xlabel("speed (m/s)")
        ax.set_ylabel("step length (m)")
        ax.set_title(_label(key), fontsize=9)
        ax.legend(fontsize=7, loc="upper left")
    fig.suptitle("Predicted effort per distance (Eq. 26 / L)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    return path


def fig_chosen_step_length(rows, path: Path) -> Path | None:
    result = analyse(rows)
    optima = result["optimal_step_lengths"]
    if not optima:
        return None
    fig = _figure(figsize=(6, 4.4))
    ax = fig.subplots()
    speeds = [o["speed"] for o in optima]
    vv = np.linspace(min(speeds) * 0.95, max(speeds) * 1.05, 60)
    ax.plot(vv, measured_step_length(vv), "--", color="orange", label=MEASURED_RELATION["label"])
    for f in result["power_law_fits"]:
        key = (f["backpack_kg"], f["height"], f["mass"])
        mine = [o for o in optima if (o["backpack_kg"], o["height"], o["mass"]) == key]
        line, = ax.plot([o["speed"] for o in mine if o["bracketed"]],
                        [o["step_length"] for o in mine if o["bracketed"]], "o", label=f"model, {_label(key)}")
        edge = [o for o in mine if not o["bracketed"]]
        if edge:
            ax.plot([o["speed"] for o in edge], [o["step_length"] for o in edge], "^", mfc="none",
                    color=line.get_color(), label="grid minimum at the edge (not bracketed)")
        if f["fit"]:
            fit = f["fit"]
            ax.plot(vv, fit["coefficient"] * vv ** fit["exponent"], "-", color=line.get_color(),
                    label=f"fit L = {fit['coefficient']:.2f} V^{fit['exponent']:.2f}")
    ax.set_xlabel("speed (m/s)")
    ax.set_ylabel("step length of least effort per distance (m)")
    ax.set_title("The step length the model predicts people choose", fontsize=10)
    ax.legend(fontsize=7, loc="best", framealpha=0.6)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    return path


def fig_loads(rows, path: Path) -> Path | None:
    if len({r["backpack_kg"] for r in rows}) < 2:
        return None
    series = defaultdict(list)
    for r in rows:
        series[(r["speed"], r["step_length"], r["height"], r["mass"])].append(r)
    keys = sorted(series)
    if len(keys) > 8:  # the conditions nearest the paper's normal walking
        keys = sorted(keys, key=lambda k: (abs(k[0] - 1.2) + abs(k[1] - 0.6), k))[:8]
    panels = (("trunk_lean_mean_deg", "trunk forward lean, mean (deg)"),
              ("peak_vgrf_bw", "peak vertical GRF (body weights)"),
              ("effort_per_distance", "effort per distance (s/m)"))
    fig = _figure(figsize=(13, 4))
    axes = fig.subplots(1, 3)
    for key in keys:
        pts = sorted(series[key], key=lambda r: r["backpack_kg"])
        for ax, (col, label) in zip(axes, panels):
            ok = [r for r in pts if r.get("success") and r.get(col) is not None]
            bad = [r for r in pts if not r.get("success") and r.get(col) is not None]
            line, = ax.plot([r["backpack_kg"] for r in ok], [r[col] for r in ok], "-o", ms=4,
                            label=f"{key[0]:.2f} m/s, {key[1]:.2f} m")
            if bad:
                ax.plot([r["backpack_kg"] for r in bad], [r[col] for r in bad], "x", color=line.get_color())
            ax.set_xlabel("backpack (kg)")
            ax.set_ylabel(label)
    axes[0].legend(fontsize=7)
    fig.suptitle("Loads (x: not converged)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    return path


def plot_sweep(out) -> list[Path]:
    """The sweep's figures in ``OUT/plots/`` and ``OUT/analysis.json``, from ``summary.parquet``."""
    from .summary import read_summary

    out = Path(out)
    rows = read_summary(out)
    plots = out / "plots"
    plots.mkdir(exist_ok=True)
    paths = [p for p in (fig_effort_contour(rows, plots / "sweep_effort_contour.png"),
                         fig_chosen_step_length(rows, plots / "sweep_chosen_step_length.png"),
                         fig_loads(rows, plots / "sweep_loads.png")) if p is not None]
    result = analyse(rows)
    (out / "analysis.json").write_text(json.dumps(result, indent=1) + "\n")
    return paths + [out / "analysis.json"]
