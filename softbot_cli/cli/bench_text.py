"""What `softbot bench` prints without --json: each benchmark's result as a table."""

from __future__ import annotations


def _pm(mean: float, std: float | None, fmt: str = "{:.2f}") -> str:
    return fmt.format(mean) + ("" if std is None else " ± " + fmt.format(std))


def _row(name: str, m: dict, paper: dict | None) -> str:
    line = f"{name:<10}{_pm(m['seconds'], m['seconds_std']):>20}{_pm(m['fps'], m['fps_std']):>20}"
    if paper is not None:
        line += f"{paper['seconds']:>12.2f}{paper['fps']:>15.2f}"
    return line


def table2_text(r: dict) -> str:
    """Table II beside the paper's, the per-step breakdown, the control step and the machine."""
    p = r["paper"]
    models = r["models"]
    mesh = r["mesh"]
    head = (
        f"softbot bench: {r['modules']} module(s), {r['scenario']['trajectory']} open loop, {r['steps']} steps "
        f"x {r['repeat']} run(s); mesh '{mesh['spec']}' ({mesh['nodes']} nodes, {mesh['tetrahedra']} tets; "
        f"full {mesh['full_dofs']} dofs, reduced {mesh['reduced_dofs']} dofs); rtol {r['rtol']:g}"
    )
    lines = [
        head,
        "",
        f"{'':<10}{'seconds':>20}{'steps/s':>20}{'paper s':>12}{'paper steps/s':>15}",
        _row("full", models["full"], p["full"]),
        _row("reduced", models["reduced"], p["reduced"]),
    ]
    sp = r["speedup"]
    lines.append(f"{'speedup':<10}{'':>20}{_pm(sp['mean'], sp['std']):>20}{'':>12}{p['speedup']:>15.2f}")
    extra = {
        "hyper": lambda m: (
            f"{m['elements']} of {m['elements_total']} tets, speedup {r['speedup_hyper']['mean']:.1f}, "
            f"calibration tips within {max(m['tip_difference_to_plain_mm'].values()):.3g} mm of the plain model"
        ),
        "sections": lambda m: (
            f"{m['dofs']} dofs, {m['section_modes']} section modes per frame; median step "
            f"{r['sections_step_ratio_to_rigid']['median']:.2f}× the rigid model's"
        ),
        "sections_hyper": lambda m: (
            f"{m['elements']} of {m['elements_total']} tets; median step "
            f"{r['sections_hyper_step_ratio_to_rigid_hyper']['median']:.2f}× the rigid hyper-reduced model's"
        ),
    }
    for kind, note in extra.items():
        if kind in models:
            name = "sect.hyper" if kind == "sections_hyper" else kind
            lines.append(_row(name, models[kind], None) + f"   (extra mode: {note(models[kind])})")
    lines += [
        "(paper: 1000 steps; its seconds scale with the step count)",
        "",
        (
            f"per step [ms]{'force+stiff':>13}{'projection':>12}{'lin. solve':>12}{'QP':>8}{'other':>8}"
            f"{'median':>9}{'p99':>9}{'Newton it.':>12}{'tangents':>10}"
        ),
    ]
    for name, m in models.items():
        b = m["breakdown_ms_per_step"]
        lines.append(
            f"{name:<13}{b['force_stiffness']:>13.2f}{b['projection']:>12.2f}{b['linear_solve']:>12.2f}"
            f"{b['qp']:>8.2f}{b['other']:>8.2f}{m['step_ms']['median']:>9.2f}{m['step_ms']['p99']:>9.2f}"
            f"{m['newton_iterations']['mean']:>12.2f}{m['tangent_evaluations_per_step']:>10.2f}"
        )
    c = r["control_step"]
    mc = r["machine"]
    lines += [
        "",
        f"control step (reduced: linearization + QP + solve): median {c['median_ms']:.2f} ms, p99 {c['p99_ms']:.2f} ms",
        f"full model solver: {r['solver']} (measured: {models['full']['solver_selection_ms'] or 'not measured'})",
        (
            f"machine: {mc['cpu']}, {mc['logical_cores']} logical cores, {mc['numba_threads']} kernel threads "
            f"({mc['numba_threading_layer']}); numpy {mc['numpy']}, scipy {mc['scipy']}, numba {mc['numba']}; "
            f"load average {mc['load_average_before']} -> {mc['load_average']}"
        ),
    ]
    return "\n".join(lines)


def plant_text(r: dict) -> str:
    """The virtual rig's plant step (and the plain-Newton reference)."""
    sc, ms, mesh = r["scenario"], r["plant_step_ms"], r["mesh"]
    lines = [
        f"softbot bench plant: {r['modules']} module(s), {sc['trajectory']} closed loop on the virtual rig, "
        f"{sc['steps']} steps; mesh '{mesh['spec']}' ({mesh['tetrahedra']} tets, {r['full_dofs']} dofs), "
        f"{r['material']}, rtol {r['rtol']:g}, solver {r['solver']}",
        f"plant step [ms]: median {ms['median']:.1f}, p90 {ms['p90']:.1f}, max {ms['max']:.1f} (mean {ms['mean']:.1f})",
        f"Newton iterations per step {r['newton_iterations_mean']:.2f}, factorisations per step "
        f"{r['factorizations_per_step']:.3f}, load-step retries {r['load_step_retries']}",
    ]
    ref = r.get("reference")
    if ref:
        d = ref["tip_difference_mm"]
        lines.append(
            f"tips against plain Newton (fresh factorisation every iteration, {ref['step_ms_median']:.0f} ms per step): "
            f"max {d['max']:.2e} mm, median {d['median']:.2e} mm"
        )
    mc = r["machine"]
    lines.append(f"load average {mc['load_average_before']} -> {mc['load_average']}")
    return "\n".join(lines)


def scaling_text(r: dict) -> str:
    """The scaling study: cost per step on every mesh and the fitted exponents."""
    head = (
        f"softbot bench scaling: {r['modules']} module(s), {r['steps']} steps per mesh, "
        f"elements span {r['element_span']:.1f}x"
    )
    lines = [head, f"{'mesh':<48}{'tets':>8}{'full ms/step':>14}{'reduced ms/step':>17}{'speedup':>9}"]
    for m in r["meshes"]:
        lines.append(
            f"{m['mesh']:<48}{m['tetrahedra']:>8}{m['full']['step_ms_mean']:>14.2f}"
            f"{m['reduced']['step_ms_mean']:>17.2f}{m['speedup']:>9.1f}"
        )
    f = r["fit"]
    lines.append(
        f"cost exponent (time per step ~ tets^b): full b = {f['full']['exponent']:.3f} (R² {f['full']['r2']:.3f}), "
        f"reduced b = {f['reduced']['exponent']:.3f} (R² {f['reduced']['r2']:.3f})"
    )
    if r.get("plot"):
        lines.append(f"plot: {r['plot']}")
    return "\n".join(lines)
