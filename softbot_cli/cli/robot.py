"""`softbot robot check`: validate a robot description, mesh it and describe it (docs/robots.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from softbot_cli.cli.common import JsonOpt, emit
from softbot_cli.mesh.presets import PRESETS


def _fmt(x: float) -> str:
    return f"{x:g}"


def _human(r: dict[str, Any]) -> str:
    paper = (
        f" (the paper's robot, {r['paper_robot']} module{'s' if r['paper_robot'] != 1 else ''})"
        if r["paper_robot"]
        else ""
    )
    lines = [f"design     {r['design']}{paper}", f"file       {r['file']}"]
    if r["notes"]:
        lines.append(f"notes      {r['notes']}")
    lines.append(f"modules    {len(r['modules'])}, tip at z = {_fmt(r['tip_z_mm'])} mm")
    for m in r["modules"]:
        z0, z1 = m["z_mm"]
        c0, c1 = m["chamber_z_mm"]
        lines.append(
            f"  m{m['index']}: z = {_fmt(z0)} … {_fmt(z1)} mm, chambers z = {_fmt(c0)} … {_fmt(c1)} mm, "
            f"{m['frames']} frames ({_fmt(m['frame_spacing_mm'])} mm)"
        )
        for c in m["chambers"]:
            lines.append(
                f"    {c['name']:<7} {_fmt(c['angle_deg']):>5}°  r = {_fmt(c['circle_radius_mm'])} mm  "
                f"Ø {_fmt(c['inner_diameter_mm'])}/{_fmt(c['outer_diameter_mm'])} mm  "
                f"{'fibers' if c['fibers'] else 'no fibers'}  -> {c['actuator'] or 'passive'}"
            )
    lines.append(f"actuators  {len(r['actuators'])}")
    for a in r["actuators"]:
        bend = (
            "" if a["bend_direction_deg"] is None else f"  (bends towards {_fmt(round(a['bend_direction_deg'], 3))}°)"
        )
        lines.append(f"  {a['index']}: {a['name']:<12} {', '.join(a['chambers'])}{bend}")
    lines.append(f"passive    {', '.join(r['passive']) or '-'}")
    lines.append("trackers   " + ", ".join(f"{t['name']} (z = {_fmt(t['z_mm'])} mm)" for t in r["trackers"]))
    mat = r["material"]
    lines.append(
        f"material   {mat['law']}, E = {_fmt(mat['young_kpa'])} kPa, ν = {_fmt(mat['poisson'])}, "
        f"ρ = {_fmt(mat['density_kg_m3'])} kg/m³; fibers {_fmt(r['fibers']['stiffness_n_per_mm'])} N/mm"
    )
    mesh = r["mesh"]
    lines.append(
        f"mesh       {mesh['spec']}: {mesh['nodes']} nodes, {mesh['tetrahedra']} tetrahedra"
        f"{' (10-node)' if mesh['order'] == 2 else ''}, {mesh['cavities']} cavities, {mesh['fibers']} fiber segments, "
        f"{mesh['frames']} frames, {mesh['volume_mm3']:.1f} mm³, quality ≥ {mesh['quality_min']:.3f}, {mesh['seconds']:.2f} s"
    )
    works = [k for k, v in r["pipeline"].items() if v]
    not_yet = [k for k, v in r["pipeline"].items() if not v]
    lines.append(f"runs on    {', '.join(works)}" + (f"; not yet: {', '.join(not_yet)}" if not_yet else ""))
    if r["plot"]:
        lines.append(f"plot       {r['plot']}")
    return "\n".join(lines)


def register(app: typer.Typer) -> None:
    robot = typer.Typer(help="Robot description files: check a design.", no_args_is_help=True)
    app.add_typer(robot, name="robot")

    @robot.command("check")
    def check(
        design: Annotated[
            str, typer.Argument(help="A robot description file (YAML) or a shipped design's stem, e.g. three-chamber.")
        ],
        mesh: Annotated[
            str,
            typer.Option(
                "--mesh",
                help=f"Mesh preset ({', '.join(PRESETS)}), a preset with overrides (e.g. 'coarse:order=2'), or a mesh file.",
            ),
        ] = "coarse",
        plot: Annotated[
            Optional[Path],
            typer.Option("--plot", help="Write a top view of the cross-section (PNG, SVG, PDF by suffix)."),
        ] = None,
        force: Annotated[bool, typer.Option("--force", help="Let --plot replace an existing file.")] = False,
        as_json: bool = JsonOpt,
    ) -> None:
        """Validate a robot design, mesh it and print its modules, chambers, actuators, trackers and mesh size."""
        from softbot_cli.mesh.check import check_design

        emit(check_design(design, mesh, plot, force), as_json, _human)
