"""Mesh resolutions: the named presets and the `name:key=value` spec syntax."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from softbot_cli.config import ConfigValueError, check
from softbot_cli.errors import UserError

# --- presets --------------------------------------------------------------------------------


@dataclass(frozen=True)
class MeshPreset:
    """Mesh resolution. Lengths mm, areas mm², angles degrees.

    max_area: largest cross-section triangle (Triangle ``a``); also sets the boundary edge length
        h = sqrt(4·max_area/√3) (edge of the equilateral triangle of that area).
    min_angle: smallest triangle angle Triangle aims for (``q``; ≤ 34° to be sure it terminates).
    circle_segments: fewest segments on a full circle (chamber D_ci, fiber wall D_co, slots);
        larger circles get more so that no boundary edge exceeds h.
    dz: largest layer thickness along z (gaps between breakpoints are split uniformly).
    equal_area: the chamber (D_ci) and fiber-wall (D_co) polygons get the area of their circles
        (vertices at r·sqrt(θ / sin θ), θ = 2π / segments) instead of being inscribed in them, so
        the cavity volume and the cap force p·A are exact on every mesh (off by default: the
        presets' measured results are for inscribed polygons; docs/convergence.md §4).
    order: 1 linear tetrahedra (docs/design.md §5), 2 quadratic 10-node tetrahedra with curved walls and
        fiber rings at every node plane (quadratic_mesh.py; full model only; off by default).
    """

    max_area: float
    min_angle: float
    circle_segments: int
    dz: float
    equal_area: bool = False
    order: int = 1

    def __post_init__(self) -> None:
        check(self.max_area > 0, "max_area", f"must be positive, got {self.max_area}")
        check(0 < self.min_angle <= 34, "min_angle", f"must be in (0, 34] degrees, got {self.min_angle}")
        check(self.circle_segments >= 4, "circle_segments", f"must be at least 4, got {self.circle_segments}")
        check(self.dz > 0, "dz", f"must be positive, got {self.dz}")
        check(self.order in (1, 2), "order", f"must be 1 or 2, got {self.order}")
        check(
            not (self.order == 2 and self.equal_area),
            "equal_area",
            "not with order=2 (its curved walls have the circles' areas)",
        )


# Tuned for the paper geometry; see the final numbers with `softbot build --mesh NAME`.
PRESETS: dict[str, MeshPreset] = {
    # tests: ~7k tets per module. Its floor: ~200 section triangles (six chambers with D_ci/D_co
    # hexagon rings, the 0.18 mm gaps between slots and chamber walls) x 13 layers (the layer
    # planes include every beam frame, 5 mm apart), so dz does not matter below 5 mm here.
    "coarse": MeshPreset(max_area=2.0, min_angle=25.0, circle_segments=6, dz=5.0),
    # ~36k tets per module: the experiments' mesh (virtual rig, calibration, benchmarks), 11 % stiffer
    # than `default` at 200 kPa (docs/convergence.md)
    "medium": MeshPreset(max_area=0.25, min_angle=28.0, circle_segments=12, dz=3.0),
    # ~180k tets per module: the full FEM's mesh (tip at 200 kPa in pair 0 within 2 % of fine: 1.73 %)
    "default": MeshPreset(max_area=0.1, min_angle=28.0, circle_segments=18, dz=1.5),
    # convergence check: default's section, half its layer thickness (~1.7x the tets)
    "fine": MeshPreset(max_area=0.1, min_angle=28.0, circle_segments=18, dz=0.75),
}

# The mesh of the experiment pipeline: the shipped calibrations (calibration/*.yaml), the virtual rig
# (experiments/rig-virtual.yaml), sweeps and `softbot bench`. `default` is 5x the tets: every control
# step of the full-FEM virtual rig and every reduced-model assembly would cost 5x, and every measured
# result of the README is on this mesh.
EXPERIMENT_MESH = "medium"


def _flag(text: str) -> bool:
    flags = {"0": False, "1": True, "false": False, "true": True}
    if text.lower() not in flags:
        raise ValueError(text)
    return flags[text.lower()]


# preset-spec value parsers (and what a bad value is not) for the fields that are not floats
_SPEC_PARSERS: dict[str, tuple[Any, str]] = {
    "circle_segments": (int, "a number"),
    "order": (int, "1 or 2"),
    "equal_area": (_flag, "0, 1, true or false"),
}


def get_preset(preset: str | MeshPreset) -> MeshPreset:
    """A MeshPreset from a MeshPreset, a preset name, or a spec 'NAME:key=value,…'.

    The spec form overrides fields of a named preset, e.g. 'default:dz=1.5,circle_segments=16'
    (NAME may be omitted: ':dz=1.5' means 'default:dz=1.5'). UserError for an unknown name, an
    unknown key or a bad value."""
    if isinstance(preset, MeshPreset):
        return preset
    name, sep, spec = preset.partition(":")
    name = name.strip() or ("default" if sep else name)
    if name not in PRESETS:
        raise UserError(f"unknown mesh preset '{preset}' (choose {', '.join(PRESETS)}, or give a mesh file)")
    if not sep:
        return PRESETS[name]
    fields = {f.name: f.type for f in dataclasses.fields(MeshPreset)}
    changes: dict[str, Any] = {}
    for item in filter(None, (x.strip() for x in spec.split(","))):
        key, eq, value = (t.strip() for t in item.partition("="))
        if not eq or key not in fields:
            raise UserError(f"mesh preset '{preset}': '{item}' is not key=value with key in {', '.join(fields)}")
        parse, kind = _SPEC_PARSERS.get(key, (float, "a number"))
        try:
            changes[key] = parse(value)
        except ValueError:
            raise UserError(f"mesh preset '{preset}': {key}: '{value}' is not {kind}") from None
    try:
        return dataclasses.replace(PRESETS[name], **changes)
    except ConfigValueError as e:
        raise UserError(f"mesh preset '{preset}': {e.key}: {e.message}") from None


def is_preset(text: str) -> bool:
    """True if `text` names a preset or a preset spec (not a file)."""
    name = text.partition(":")[0].strip()
    return text in PRESETS or (":" in text and (name in PRESETS or name == "") and "=" in text)
