"""The report's output: plots (PNG) and report.md from the figures of one run."""
from __future__ import annotations

import math

from .. import metrics
from .cases import CONSERVATIVE_LABEL, martin_moyce


def plots(results, out):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    files = []
    T_exp, Z_exp = martin_moyce()
    for case in ("dam_break_2d", "dam_break_3d"):
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.plot(T_exp, Z_exp, "ko", label="Martin & Moyce 1952 (n² = 2)")
        for i, r in enumerate(results[case]):
            if "T" in r:  # the colour cycle has 10 colours: a new line style after each 10
                ax.plot(r["T"], r["Z"], ("-", "--", ":")[i // 10 % 3], label=r["setting"])
        ax.set_xlabel("T = t √(2g/a)")
        ax.set_ylabel("Z = front / a")
        ax.set_title(f"surge front, {case}")
        ax.legend(fontsize=7)
        files.append(_save(fig, out / f"{case}_front.png"))
    for case, rows in results.items():
        ok = [r for r in rows if math.isfinite(r.get("error", math.nan))]
        if not ok:
            continue
        fig, ax = plt.subplots(figsize=(6, 4))
        cost = [r["cost_s_per_sim_s"] for r in ok]
        err = [r["error"] for r in ok]
        ax.scatter(cost, err)
        for r in ok:
            ax.annotate(r["setting"], (r["cost_s_per_sim_s"], r["error"]), fontsize=6)
        front = metrics.pareto_front(cost, err)
        ax.plot([cost[i] for i in front], [err[i] for i in front], "r-", label="Pareto front")
        ax.set_xscale("log")
        ax.set_xlabel("wall-clock s per simulated s")
        ax.set_ylabel(ERROR_LABEL[case])
        ax.set_title(f"error against run time: {case}")
        ax.legend(fontsize=7)
        files.append(_save(fig, out / f"{case}_pareto.png"))
    slosh = [r for r in results["sloshing_2d"] if "t" in r]
    if slosh:
        fig, ax = plt.subplots(figsize=(6, 3))
        for r in slosh:
            ax.plot(r["t"], r["com_x"], label=f"{r['setting']}: T = {r['period_s']:.3f} s")
        ax.set_title(f"sloshing: centre of mass (theory T = {slosh[0]['theory_period_s']:.3f} s)")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("x̄ (m)")
        ax.legend(fontsize=7)
        files.append(_save(fig, out / "sloshing_2d.png"))
    return files


def _save(fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt
    plt.close(fig)
    return path.name


ERROR_LABEL = {"hydrostatic_3d": "mean |p − ρ₀ g d| / p_bottom",
               "dam_break_2d": "RMS of Z − Z_experiment", "dam_break_3d": "RMS of Z − Z_experiment",
               "sloshing_2d": "|T − T_theory| / T_theory"}


def recommend(rows):
    """(fastest setting within 1.5× of the best error, most accurate setting)."""
    ok = [r for r in rows if math.isfinite(r.get("error", math.nan))]
    if not ok:
        return None, None
    best = min(ok, key=lambda r: r["error"])
    good = [r for r in ok if r["error"] <= 1.5 * best["error"]]
    return min(good, key=lambda r: r["cost_s_per_sim_s"]), best


def row_note(case, r):
    """The case's own figures of one accuracy row, for the table's notes column."""
    if case == "hydrostatic_3d":
        return (f"max |ρ/ρ₀−1| {r['max_abs_density_error']:.3f}, max compression {r['max_compression']:.4f}, "
                f"KE {r['residual_kinetic_energy_j']:.2e} J, depth {100 * r['depth_error']:+.2f} % of N m/(ρ₀ A)")
    if case == "sloshing_2d":
        return (f"T = {r['period_s']:.4f} s vs {r['theory_period_s']:.4f} s, decay {r['decay_rate_per_s']:.2f}/s "
                f"from {1000 * r['com_amplitude_m']:.1f} mm")
    return (f"a = {r['a_m']:.3f} m, H = {r['H_m']:.3f} m, {r['points_compared']} points, "
            f"front speed dZ/dT over T = {r['front_speed_window'][0]:g}–{r['front_speed_window'][1]:.1f} "
            f"{r['front_speed']:.2f} "
            f"(experiment {r['experiment_front_speed']:.2f})")


def write_markdown(report, out):
    lines = [f"# sph_ros accuracy, cost and stability report ({'quick' if report['quick'] else 'full'})", "",
             f"Machine: {report['machine']['cpu']}, {report['machine']['threads']} Numba threads; "
             f"Python {report['machine']['python']}, numba {report['machine']['numba']}, "
             f"numpy {report['machine']['numpy']}. Written {report['machine']['date']} in "
             f"{report['wall_s']:.0f} s. Every number below comes from this run.", ""]
    for case, rows in report["accuracy"].items():
        lines += [f"## {case}", "", f"Error: {ERROR_LABEL[case]}. Cost: wall-clock seconds per simulated second.", "",
                  "| setting | particles | error | cost (s/s) | notes |", "|---|---|---|---|---|"]
        front = metrics.pareto_front([r["cost_s_per_sim_s"] for r in rows],
                                     [r["error"] if math.isfinite(r["error"]) else math.inf for r in rows])
        for i, r in enumerate(rows):
            mark = " **(Pareto)**" if i in front else ""
            note = row_note(case, r) if math.isfinite(r.get("error", math.nan)) else r.get("why", "")
            lines.append(f"| {r['setting']}{mark} | {r['particles']} | {r['error']:.4g} | "
                         f"{r['cost_s_per_sim_s']:.3g} | {note} |")
        fast, best = recommend(rows)
        if fast:
            lines += ["", f"Interactive use: **{fast['setting']}** (error {fast['error']:.3g} at "
                          f"{fast['cost_s_per_sim_s']:.3g} s/s). Accurate: **{best['setting']}** "
                          f"(error {best['error']:.3g} at {best['cost_s_per_sim_s']:.3g} s/s).", ""]
    lines += ["## Stability matrix", "",
              "| case | must be stable | stable | max ρ/ρ₀ | escaped | NaN | energy gain (unforced) | at lid | why |",
              "|---|---|---|---|---|---|---|---|---|"]
    for r in report["stability"]:
        gain = "—" if r["energy_gain"] is None else f"{r['energy_gain']:+.3f}"
        lines.append(f"| {r['case']} | {'yes' if r['must_be_stable'] else 'no'} | "
                     f"{'yes' if r['stable'] else '**NO**'} | {r['max_density_ratio']:.2f} | {r['escaped']} | "
                     f"{r['nan']} | {gain} | {r['stuck_at_lid']} | {r['why']} |")
    failing = [r for r in report["stability"] if not r["stable"]]
    lines += ["", ("Failing combinations: " + "; ".join(f"{r['case']} ({r['why'] or 'unstable'})" for r in failing))
              if failing else "Every combination ran stable.", "",
              "Energy gain is (E_max − E₀)/|E₀| over the run of kinetic + potential + elastic energy "
              "(Σ m k (ln(ρ/ρ₀) + ρ₀/ρ − 1), the work stored by p = k(ρ − ρ₀)); viscosity and inelastic "
              "walls only remove energy, so a gain in an unforced case is energy the scheme made.", "",
              "Why stiff WCSPH gains energy: model.md sums density with Poly6 (4.17) but takes the "
              "pressure force from Spiky's gradient (4.19), so the force is not the gradient of the "
              "elastic energy: it does net work around closed particle paths, in proportion to k, and a "
              "smaller Δt does not change that (the λ = 0.1 rows). Evolving density by the continuity "
              "equation with the force's own gradient, dρ/dt = Σ m (v_i − v_j)·∇W_spiky (scene "
              f"`density: continuity`, rows '{CONSERVATIVE_LABEL}'), makes the pressure's work equal the "
              "change of elastic energy (`test_solver.py::test_pressure_force_conserves_energy_with_"
              "continuity_density`). Negative pressure adds a second source: a free surface's kernel sum "
              "falls short of ρ₀, so at rest it holds elastic energy ∝ k that the tension releases as "
              "motion (`negative_pressure: false` clamps p ≥ 0).", "",
              "PCISPH on the thesis scenes' kernels sums density with Poly6 and pushes with Spiky's "
              "gradient, the same pair: it holds the density target, but over longer runs it gains "
              "energy too (PCISPH dam break row) and the sloshing layer, settling from rest, blows up "
              "from the floor; a smaller Δt does not help. Use it there for short transients only. On "
              "the water's cubic spline, with the walls in the sums (the PCISPH water rows), one kernel "
              "serves both and it is stable.", "",
              "## Cost of each pass, per scene", "",
              "| scene | particles | viscosity | surface tension | sort | density | forces | integrate |",
              "|---|---|---|---|---|---|---|---|"]
    for name, c in report["pass_costs"].items():
        p = c["pass_ms_per_step"]
        lines.append(f"| {name} ({c['dim']}D) | {c['particles']} | {c['uses_viscosity']} | "
                     f"{c['uses_surface_tension']} | {p['sort']:.2f} | {p['density']:.2f} | {p['forces']:.2f} | "
                     f"{p['integrate']:.2f} |")
    lines += ["", "The force pass takes the sums of every term and applies those the scene enables: a test "
                  "per term inside the pair loop kept it scalar, and cost more than the sums it skipped "
                  "(``forces._pair_terms``).", "",
              "Plots: " + ", ".join(f"![{p}]({p})" for p in report["plots"]), ""]
    (out / "report.md").write_text("\n".join(lines))
