"""meshio import and export of a TetMesh (`export_vtu` writes what `load_mesh` reads)."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softbot_cli.errors import UserError
from softbot_cli.mesh.extrude import canonical_edges
from softbot_cli.mesh.tetmesh import Cavity, TetMesh, enclosed_volume, tet_volumes
from softbot_cli.robot.geometry import RobotGeometry

# --- meshio I/O ------------------------------------------------------------------------------


def export_vtu(
    mesh: TetMesh,
    path: str | Path,
    displacement: NDArray[np.float64] | None = None,
    point_data: dict[str, NDArray[Any]] | None = None,
) -> Path:
    """Write the mesh for ParaView (format from the suffix; VTU intended).

    Points are the rest nodes, or rest + displacement (then also point data "displacement").
    Cell blocks: "tetra" (all tets) and "triangle" (all cavity triangles, cavity after cavity);
    "tetra10" and "triangle6" for a quadratic mesh (which `load_mesh` does not read back).
    Cell data "chamber" and "pair": the cavity's global chamber and pair index on triangles, −1 on
    tets. Point data "fixed": 1 on clamped nodes. `point_data` adds further (N, …) arrays.
    UserError when the file cannot be written."""
    import meshio  # noqa: PLC0415

    path = Path(path)
    points = np.array(mesh.nodes, dtype=np.float64)
    pdata: dict[str, NDArray[Any]] = {}
    fixed = np.zeros(mesh.n_nodes, dtype=np.int8)
    fixed[mesh.fixed] = 1
    pdata["fixed"] = fixed
    if displacement is not None:
        u = np.asarray(displacement, dtype=np.float64)
        if u.shape != points.shape:
            raise ValueError(f"displacement must have shape {points.shape}, got {u.shape}")
        points = points + u
        pdata["displacement"] = u
    for name, arr in (point_data or {}).items():
        arr = np.asarray(arr)
        if arr.shape[0] != mesh.n_nodes:
            raise ValueError(f"point data '{name}' has {arr.shape[0]} rows, expected {mesh.n_nodes}")
        pdata[name] = arr
    tris = [c.triangles for c in mesh.cavities]
    tri = np.concatenate(tris) if tris else np.empty((0, 3 * mesh.order), np.int64)
    ch = np.concatenate(
        [np.full(len(c.triangles), c.chamber, np.int64) for c in mesh.cavities] or [np.empty(0, np.int64)]
    )
    pr = np.concatenate([np.full(len(c.triangles), c.pair, np.int64) for c in mesh.cavities] or [np.empty(0, np.int64)])
    minus = np.full(len(mesh.tets), -1, np.int64)
    out = meshio.Mesh(
        points,
        [("tetra10", np.asarray(mesh.tets)), ("triangle6", tri)]
        if mesh.order == 2
        else [("tetra", np.asarray(mesh.tets)), ("triangle", tri)],
        point_data=pdata,
        cell_data={"chamber": [minus, ch], "pair": [minus, pr]},
    )
    if not path.parent.is_dir():
        raise UserError(f"{path}: cannot write mesh: directory {path.parent} does not exist")
    captured = io.StringIO()  # keep meshio's messages off stdout (--json)
    try:
        with contextlib.redirect_stdout(captured):
            out.write(path)
    except (Exception, SystemExit) as e:  # meshio raises assorted types (WriteError, OSError, KeyError)
        raise UserError(f"{path}: cannot write mesh: {_one_line(e)}") from None
    return path


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split()) or type(e).__name__
    return text[:200]


_CHAMBER_SET = re.compile(r"^chamber[_\- ]?(\d+)$", re.IGNORECASE)


def _cavity_tags(m: Any, tri_blocks: list[int]) -> list[NDArray[np.int64] | None]:
    """Per triangle block: chamber tag per triangle (−1 untagged), or None when nothing tags it.

    Sources, first found wins: cell data "chamber"; cell sets named chamber_<N>; gmsh physical
    groups named chamber_<N> (cell data "gmsh:physical" + field data)."""
    tags: list[NDArray[np.int64] | None] = [None] * len(tri_blocks)
    if "chamber" in m.cell_data:
        for t, b in enumerate(tri_blocks):
            tags[t] = np.rint(np.asarray(m.cell_data["chamber"][b], dtype=np.float64)).astype(np.int64).ravel()
        return tags
    sets = {int(mt.group(1)): v for k, v in (m.cell_sets or {}).items() if (mt := _CHAMBER_SET.match(str(k)))}
    if sets:
        for t, b in enumerate(tri_blocks):
            tag = np.full(len(m.cells[b].data), -1, np.int64)
            for ch, blocks in sets.items():
                sel = blocks[b] if b < len(blocks) else None
                if sel is not None and len(sel):
                    tag[np.asarray(sel, dtype=np.int64)] = ch
            tags[t] = tag
        return tags
    if "gmsh:physical" in m.cell_data and m.field_data:
        phys = {int(v[0]): int(mt.group(1)) for k, v in m.field_data.items() if (mt := _CHAMBER_SET.match(str(k)))}
        if phys:
            for t, b in enumerate(tri_blocks):
                p = np.asarray(m.cell_data["gmsh:physical"][b]).astype(np.int64).ravel()
                tags[t] = np.array([phys.get(int(x), -1) for x in p], dtype=np.int64)
    return tags


def load_mesh(path: str | Path, geometry: RobotGeometry) -> TetMesh:
    """Import a tetrahedral mesh (any format meshio reads) of the robot `geometry`.

    Expected content (mm, experiment frame): cells of type "tetra" (linear; several blocks are
    joined) and the cavity surfaces as "triangle" cells tagged with their global chamber index by
    cell data "chamber" (−1 or absent for other triangles), or by cell sets / gmsh physical
    groups named chamber_<N>. Cell data "pair" gives the pair; without it the pair is
    geometry.pair_of_chamber(chamber). This is what `export_vtu` writes.

    Repairs: tets with negative volume are reordered; nodes no tet uses are dropped and the rest
    renumbered in order; a cavity whose normals all point inwards is flipped.
    Derived: fibers are the edges of each cavity's non-horizontal triangles whose two nodes lie at
    the same z (the chamber loops in planes of constant z, for a generated mesh exactly the
    generated fibers); fixed nodes are those with z ≤ 0.
    UserError (one line naming the file) for: missing or unreadable file, no tetra cells, indices
    out of range, degenerate tets, no tagged cavity triangles, a chamber or pair index the geometry
    does not have, a pair without cavity, a cavity that is not closed or not consistently oriented,
    cavity triangles that are not faces of the tets, no node at z ≤ 0."""
    import meshio  # noqa: PLC0415

    path = Path(path)
    where = str(path)

    def fail(msg: str) -> UserError:
        return UserError(f"mesh file {where}: {msg}")

    if not path.exists():
        raise fail("not found")
    if not path.is_file():
        raise fail("not a file")
    # meshio prints reader errors to stdout/stderr and calls sys.exit(1) when no reader succeeds:
    # capture both (stdout must stay clean for --json) and turn every failure into one line.
    captured = io.StringIO()
    try:
        with contextlib.redirect_stdout(captured), contextlib.redirect_stderr(captured):
            m = meshio.read(path)
    except (Exception, SystemExit) as e:  # ReadError, ParseError, ValueError, SystemExit …
        detail = _one_line(e) if not isinstance(e, SystemExit) else ""
        said = " ".join(captured.getvalue().replace(str(path), "").replace("Error:", "").split()).strip(" :")
        raise fail(f"cannot read: {detail or said or 'unknown format'}"[:240]) from None

    points = np.asarray(m.points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise fail(f"points must be 3D, got shape {points.shape}")
    if not np.all(np.isfinite(points)):
        raise fail("non-finite point coordinates")
    tet_blocks = [i for i, c in enumerate(m.cells) if c.type == "tetra"]
    tri_blocks = [i for i, c in enumerate(m.cells) if c.type == "triangle"]
    if not tet_blocks:
        kinds = sorted({c.type for c in m.cells})
        raise fail(f"no linear tetra cells (found: {', '.join(kinds) or 'no cells'})")
    tets = np.concatenate([np.asarray(m.cells[i].data, dtype=np.int64).reshape(-1, 4) for i in tet_blocks])
    if len(tets) == 0:
        raise fail("no tetra cells (the tetra blocks are empty)")
    n = len(points)
    if tets.min() < 0 or tets.max() >= n:
        raise fail(f"tetra node index out of range (0…{n - 1})")

    tags = _cavity_tags(m, tri_blocks)
    tri_list, ch_list, pair_list = [], [], []
    for t, b in enumerate(tri_blocks):
        tag = tags[t]
        if tag is None:
            continue
        data = np.asarray(m.cells[b].data, dtype=np.int64).reshape(-1, 3)
        if len(tag) != len(data):
            raise fail("cell data 'chamber' does not match the triangle cells")
        keep = tag >= 0
        if "pair" in m.cell_data:
            pr = np.rint(np.asarray(m.cell_data["pair"][b], dtype=np.float64)).astype(np.int64).ravel()
        else:
            pr = np.array([geometry.pair_of_chamber(int(c)) if 0 <= c < geometry.n_chambers else -1 for c in tag])
        tri_list.append(data[keep])
        ch_list.append(tag[keep])
        pair_list.append(pr[keep])
    if not tri_list or sum(len(x) for x in tri_list) == 0:
        raise fail("no cavity triangles (triangle cells tagged by cell data 'chamber')")
    tris = np.concatenate(tri_list)
    chambers = np.concatenate(ch_list)
    pairs = np.concatenate(pair_list)
    if tris.min() < 0 or tris.max() >= n:
        raise fail(f"cavity triangle node index out of range (0…{n - 1})")

    vol = tet_volumes(points, tets)
    scale = max(float(np.ptp(points, axis=0).max()), 1e-300) ** 3
    if np.any(np.abs(vol) <= 1e-14 * scale):
        raise fail(f"{int(np.sum(np.abs(vol) <= 1e-14 * scale))} degenerate (zero-volume) tetrahedra")
    neg = vol < 0
    tets[neg] = tets[neg][:, [0, 1, 3, 2]]

    used = np.zeros(n, dtype=bool)
    used[tets.ravel()] = True
    if not np.all(used[tris]):
        raise fail("cavity triangles use nodes that belong to no tetrahedron")
    new_index = np.cumsum(used) - 1
    points = points[used]
    tets = new_index[tets]
    tris = new_index[tris]

    faces = np.sort(
        _face_keys(
            np.sort(
                np.concatenate([tets[:, [0, 1, 2]], tets[:, [0, 1, 3]], tets[:, [0, 2, 3]], tets[:, [1, 2, 3]]]), axis=1
            ),
            len(points),
        )
    )
    cavities: list[Cavity] = []
    for ch in np.unique(chambers):
        sel = chambers == ch
        if not 0 <= ch < geometry.n_chambers:
            raise fail(
                f"chamber {ch} does not exist in a {geometry.n_modules}-module robot (0…{geometry.n_chambers - 1})"
            )
        pr = np.unique(pairs[sel])
        if len(pr) != 1 or not 0 <= pr[0] < geometry.n_pairs:
            raise fail(f"chamber {ch}: pair must be one index in 0…{geometry.n_pairs - 1}, got {pr.tolist()}")
        ct = tris[sel]
        problem = _closed_surface_problem(ct)
        if problem:
            raise fail(f"cavity of chamber {ch} is {problem}")
        keys = _face_keys(np.sort(ct, axis=1), len(points))
        pos = np.minimum(np.searchsorted(faces, keys), len(faces) - 1)
        if not np.all(faces[pos] == keys):
            raise fail(f"cavity of chamber {ch}: triangles are not faces of the tetrahedra")
        if enclosed_volume(points, ct) < 0:
            ct = ct[:, [0, 2, 1]]
        cavities.append(Cavity(int(ch), int(pr[0]), np.ascontiguousarray(ct)))
    missing = sorted(set(range(geometry.n_pairs)) - {c.pair for c in cavities})
    if missing:
        raise fail(f"no cavity for pair(s) {missing}")

    fibers = canonical_edges(np.concatenate([_horizontal_edges(points, c.triangles) for c in cavities]))
    fixed = np.flatnonzero(points[:, 2] <= 1e-9)
    if len(fixed) == 0:
        raise fail("no node at z ≤ 0 to clamp")
    return TetMesh(points, tets, tuple(cavities), fibers, fixed, geometry)


def _face_keys(sorted_faces: NDArray[np.int64], n: int) -> NDArray[np.int64]:
    """One integer per sorted node triple (exact while n³ < 2⁶³)."""
    f = sorted_faces.astype(np.int64)
    return (f[:, 0] * n + f[:, 1]) * n + f[:, 2]


def _closed_surface_problem(tris: NDArray[np.int64]) -> str | None:
    """None if every edge is used exactly twice, once in each direction; else what is wrong."""
    directed = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    und, counts = np.unique(np.sort(directed, axis=1), axis=0, return_counts=True)
    if np.any(counts != 2):
        return "not closed (edges not shared by exactly two triangles)"
    d_unique = np.unique(directed, axis=0)
    if len(d_unique) != len(directed):
        return "not consistently oriented"
    return None


def _horizontal_edges(points: NDArray[np.float64], tris: NDArray[np.int64], tol: float = 1e-6) -> NDArray[np.int64]:
    """Edges (node pairs at equal z) of the triangles that are not in a constant-z plane."""
    z = points[tris, 2]
    flat = np.ptp(z, axis=1) <= tol
    t = tris[~flat]
    e = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    return e[np.abs(points[e[:, 0], 2] - points[e[:, 1], 2]) <= tol]
