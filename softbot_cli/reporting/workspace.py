"""The figure of `softbot workspace`: the controller model's reachable region at one height (x-y),
or its outlines at several heights (3D)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from softbot_cli.reporting.render import new_figure


def _outline(sl: dict[str, Any], key: str) -> np.ndarray:
    a = np.radians(np.asarray(sl["angle_deg"], float))
    r = np.asarray(sl[key], float)
    pts = np.stack([r * np.cos(a), r * np.sin(a), np.full(len(a), sl["z"])], axis=1)
    return np.vstack([pts, pts[:1]])


def workspace_figure(result: dict[str, Any], path: Path) -> None:
    """Draw `result` (cli/workspace.py's JSON: slices with angle_deg, r_inner_mm, r_outer_mm, z)
    into `path` (PNG, SVG or PDF by its suffix)."""
    slices = result["slices"]
    if len(slices) == 1:
        fig = new_figure(5.0, 4.6)
        ax = fig.add_subplot(1, 1, 1)
        sl = slices[0]
        outer, inner = _outline(sl, "r_outer_mm"), _outline(sl, "r_inner_mm")
        ax.fill(outer[:, 0], outer[:, 1], color="tab:blue", alpha=0.25, label="reachable")
        ax.plot(outer[:, 0], outer[:, 1], color="tab:blue", lw=1.2)
        if np.nanmax(np.asarray(sl["r_inner_mm"], float)) > 0:
            ax.fill(inner[:, 0], inner[:, 1], color="white")
            ax.plot(inner[:, 0], inner[:, 1], color="tab:blue", lw=1.0, ls="--")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.grid(True, alpha=0.3)
        ax.set_title(f"reachable at z = {sl['z']:g} mm")
    else:
        fig = new_figure(6.0, 5.5)
        ax = fig.add_subplot(1, 1, 1, projection="3d")
        for sl in slices:
            for key, style in (("r_outer_mm", "-"), ("r_inner_mm", "--")):
                pts = _outline(sl, key)
                if np.all(np.isfinite(pts)) and (key == "r_outer_mm" or np.nanmax(pts[:, :2]) > 0):
                    ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], color="tab:blue", ls=style, lw=1.0)
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_zlabel("z (mm)")
        ax.set_title("reachable region: outlines by height")
    fig.savefig(path, dpi=110)
