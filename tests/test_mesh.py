"""Tetrahedral mesh of the robot: section, extrusion, cavities, fibers, presets, meshio I/O."""

from __future__ import annotations

import math
import time
from pathlib import Path

import meshio
import numpy as np
import pytest
from scipy.spatial import cKDTree

from softbot_cli.config import ConfigValueError
from softbot_cli.errors import UserError
from softbot_cli.mesh.extrude import extrude, layer_planes
from softbot_cli.mesh.io import export_vtu, load_mesh
from softbot_cli.mesh.presets import PRESETS, MeshPreset, get_preset
from softbot_cli.mesh.resolve import build_mesh, resolve_mesh
from softbot_cli.mesh.section import build_section, section_of
from softbot_cli.mesh.tetmesh import TetMesh, enclosed_volume, tet_quality, tet_volumes
from softbot_cli.robot.geometry import RobotGeometry, chamber_centres

G1 = RobotGeometry(n_modules=1)
G2 = RobotGeometry(n_modules=2)


def _polygon_area(xy: np.ndarray) -> float:
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _tri_normals(nodes: np.ndarray, tris: np.ndarray) -> np.ndarray:
    a, b, c = (nodes[tris[:, i]] for i in range(3))
    return 0.5 * np.cross(b - a, c - a)  # area-weighted


def _tet_faces(tets: np.ndarray) -> np.ndarray:
    return np.sort(
        np.concatenate([tets[:, [0, 1, 2]], tets[:, [0, 1, 3]], tets[:, [0, 2, 3]], tets[:, [1, 2, 3]]]), axis=1
    )


# --- kernels --------------------------------------------------------------------------------


def test_kernels_on_a_regular_tetrahedron() -> None:
    nodes = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float)
    tets = np.array([[0, 1, 2, 3]])
    vol = tet_volumes(nodes, tets)
    assert abs(abs(vol[0]) - 8 / 3) < 1e-12
    assert abs(tet_quality(nodes, tets)[0] - 1.0) < 1e-12
    flat = nodes.copy()
    flat[3] = [1 / 3, 1 / 3, -1 / 3]  # centroid of the other three: in their plane
    assert tet_quality(flat, tets)[0] < 1e-6


def test_enclosed_volume_of_a_cube_surface() -> None:
    from itertools import product

    pts = np.array(list(product([0.0, 2.0], repeat=3)))  # index = 4x + 2y + z
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    tris = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])
    # the quads above are listed counter-clockwise seen from outside: +8; flipped: −8
    assert abs(enclosed_volume(pts, tris) - 8.0) < 1e-12
    assert abs(enclosed_volume(pts, tris[:, [0, 2, 1]]) + 8.0) < 1e-12
    assert abs(enclosed_volume(pts + 5.0, tris) - 8.0) < 1e-12  # independent of the origin


# --- cross-section --------------------------------------------------------------------------


@pytest.mark.parametrize("preset", ["coarse", "medium", "default"])
def test_section_regions_areas_and_loops(preset: str) -> None:
    sec = build_section(G1, preset)
    area = sec.areas()
    assert np.all(area > 0)  # counter-clockwise, none inverted
    assert set(np.unique(sec.region).tolist()) == {-1, 0, 1, 2, 3, 4, 5}
    centres = chamber_centres(G1)
    r_ci = G1.chamber_inner_diameter / 2
    for c, loop in enumerate(sec.loops):
        xy = sec.points[loop]
        n = len(loop)
        assert n >= PRESETS[preset].circle_segments
        np.testing.assert_allclose(np.hypot(*(xy - centres[c]).T), r_ci, rtol=1e-12)
        polygon = _polygon_area(xy)
        assert abs(polygon - 0.5 * n * r_ci**2 * math.sin(2 * math.pi / n)) < 1e-12  # regular, CCW
        # the chamber region is exactly the polygon
        assert abs(area[sec.region == c].sum() - polygon) < 1e-12
    # Green's theorem over the boundary edges (used by one triangle) = area of all triangles
    t = sec.triangles
    edges = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    und, inv, cnt = np.unique(np.sort(edges, axis=1), axis=0, return_inverse=True, return_counts=True)
    assert cnt.max() == 2
    bnd = edges[cnt[inv.ravel()] == 1]
    p, q = sec.points[bnd[:, 0]], sec.points[bnd[:, 1]]
    green = 0.5 * np.sum(p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1])
    assert abs(green - area.sum()) < 1e-9 * area.sum()
    # the boundary is the outer circle and the lumen+slots outline: every boundary node lies on
    # the outer circle, the lumen circle or a slot circle
    r_o, r_l, r_s = G1.outer_diameter / 2, G1.lumen_diameter / 2, G1.slot_diameter / 2
    nodes = sec.points[np.unique(bnd)]
    r = np.hypot(*nodes.T)
    slots = np.array(
        [
            [G1.slot_radius * math.cos(math.radians(a)), G1.slot_radius * math.sin(math.radians(a))]
            for a in G1.slot_angles_deg
        ]
    )
    d_slot = np.min(np.linalg.norm(nodes[:, None] - slots[None], axis=2), axis=1)
    on = (
        (np.abs(r - r_o) < 1e-12)
        | ((np.abs(r - r_l) < 1e-12) & (d_slot >= r_s - 1e-12))
        | ((np.abs(d_slot - r_s) < 1e-12) & (r >= r_l - 1e-12))
    )
    assert np.all(on)
    # outline of the hole is one loop: boundary nodes inside r_o form a single cycle
    inner = bnd[np.hypot(*sec.points[bnd[:, 0]].T) < r_o - 1e-9]
    nxt = dict(zip(inner[:, 0].tolist(), inner[:, 1].tolist()))
    start = inner[0, 0]
    k, steps = nxt[start], 1
    while k != start:
        k, steps = nxt[k], steps + 1
    assert steps == len(inner)


def test_section_has_exact_threefold_and_mirror_symmetry() -> None:
    sec = build_section(G1, "default")
    tree = cKDTree(sec.points)
    for deg in (120.0, 240.0):
        t = math.radians(deg)
        rot = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
        dist, _ = tree.query(sec.points @ rot.T)
        assert dist.max() < 1e-12
        # chamber c goes onto chamber c + 2 (the same polygon vertices)
        for c, loop in enumerate(sec.loops):
            d, idx = tree.query(sec.points[loop] @ rot.T)
            assert d.max() < 1e-12
            assert set(idx.tolist()) == set(sec.loops[(c + int(deg) // 60) % 6].tolist())
    t = math.radians(120.0)  # mirror about the 60° line (through a slot)
    mirror = np.array([[math.cos(t), math.sin(t)], [math.sin(t), -math.cos(t)]])
    dist, _ = tree.query(sec.points @ mirror.T)
    assert dist.max() < 1e-12


def test_section_is_deterministic() -> None:
    a = section_of.__wrapped__(G1, PRESETS["coarse"])
    b = section_of.__wrapped__(G1, PRESETS["coarse"])
    assert np.array_equal(a.points, b.points) and np.array_equal(a.triangles, b.triangles)


# --- extrusion ------------------------------------------------------------------------------


@pytest.mark.parametrize("geom", [G1, G2])
def test_layer_planes_hold_breakpoints_and_respect_dz(geom: RobotGeometry) -> None:
    for preset in PRESETS.values():
        zs = layer_planes(geom, preset.dz)
        assert all(np.any(zs == b) for b in geom.breakpoints_z())
        gaps = np.diff(zs)
        assert np.all(gaps > 0) and gaps.max() <= preset.dz + 1e-12
        assert zs[0] == geom.z_bottom and zs[-1] == geom.tip_z


@pytest.mark.parametrize("which", ["mesh1", "mesh2"])
def test_positive_volumes_and_total_volume(which: str, request: pytest.FixtureRequest) -> None:
    mesh = request.getfixturevalue(which)
    g = mesh.geometry
    vol = tet_volumes(mesh.nodes, mesh.tets)
    assert vol.min() > 0
    sec = build_section(g, "coarse")
    area = sec.areas()
    solid_area = area[sec.region < 0].sum()
    chamber_area = area[sec.region >= 0].sum()
    length = g.tip_z - g.z_bottom
    caps = length - sum(b - a for a, b in (g.chamber_z_range(m) for m in range(g.n_modules)))
    expected = solid_area * length + chamber_area * caps
    assert abs(vol.sum() - expected) < 1e-9 * expected
    assert mesh.nodes[:, 2].min() == g.z_bottom and mesh.nodes[:, 2].max() == g.tip_z


@pytest.mark.parametrize("which", ["mesh1", "mesh2"])
def test_mesh_is_conforming(which: str, request: pytest.FixtureRequest) -> None:
    mesh = request.getfixturevalue(which)
    g = mesh.geometry
    faces = _tet_faces(mesh.tets)
    und, counts = np.unique(faces, axis=0, return_counts=True)
    assert counts.max() == 2  # no face shared by three tets
    assert len(np.unique(mesh.tets)) == mesh.n_nodes  # every node used
    assert np.all(np.sort(mesh.tets, axis=1)[:, :-1] != np.sort(mesh.tets, axis=1)[:, 1:])
    # every face used once lies on the outside: a cavity triangle, the bottom or top face, or a
    # lateral face over a boundary edge of the section (outer wall, lumen, slots). A diagonal
    # mismatch between neighbouring prisms would leave single faces inside the solid.
    single = und[counts == 1]
    cav = {tuple(t) for c in mesh.cavities for t in np.sort(c.triangles, axis=1).tolist()}
    sec = build_section(g, "coarse")
    t = sec.triangles
    e = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    eu, ec = np.unique(e, axis=0, return_counts=True)
    section_boundary = {tuple(x) for x in eu[ec == 1].tolist()}
    d, sidx = cKDTree(sec.points).query(mesh.nodes[:, :2])
    assert d.max() < 1e-12
    z = mesh.nodes[:, 2]
    n_cav = n_end = n_side = 0
    for f in single.tolist():
        if tuple(f) in cav:
            n_cav += 1
        elif np.ptp(z[f]) == 0:
            assert z[f[0]] in (g.z_bottom, g.tip_z)
            n_end += 1
        else:
            s = sorted(set(sidx[f].tolist()))
            assert len(s) == 2 and tuple(s) in section_boundary
            n_side += 1
    assert n_cav == sum(len(c.triangles) for c in mesh.cavities)
    n_solid = int(np.sum(sec.region < 0))
    assert n_end == 2 * len(t)  # bottom and top faces are full sections (caps)
    assert n_side == 2 * len(section_boundary) * (len(np.unique(z)) - 1)
    assert n_solid > 0


def test_fixed_nodes_are_the_clamped_ones(mesh1: TetMesh) -> None:
    z = mesh1.nodes[:, 2]
    assert np.array_equal(mesh1.fixed, np.flatnonzero(z <= 1e-9))
    assert set(np.unique(z[mesh1.fixed]).tolist()) == {-5.0, -3.0, 0.0}
    assert len(mesh1.tip_nodes()) > 0 and abs(mesh1.nodes[mesh1.tip_nodes()][:, :2].mean(axis=0)).max() < 1e-9


def test_two_modules_form_one_continuous_mesh(mesh2: TetMesh) -> None:
    z = mesh2.nodes[:, 2]
    assert z.min() == -5.0 and z.max() == 105.0
    # tets on both sides of the junction share the nodes of the z = 50 plane
    junction = set(mesh2.middle_nodes().tolist())
    zt = z[mesh2.tets]
    below = set(mesh2.tets[(zt.max(axis=1) == 50.0)].ravel().tolist()) & junction
    above = set(mesh2.tets[(zt.min(axis=1) == 50.0)].ravel().tolist()) & junction
    assert below == above == junction


# --- cavities -------------------------------------------------------------------------------


@pytest.mark.parametrize("which", ["mesh1", "mesh2"])
def test_cavities_closed_oriented_and_exact_volume(which: str, request: pytest.FixtureRequest) -> None:
    mesh = request.getfixturevalue(which)
    g = mesh.geometry
    faces = {tuple(f) for f in _tet_faces(mesh.tets).tolist()}
    centres = chamber_centres(g)
    r_ci = g.chamber_inner_diameter / 2
    assert [c.chamber for c in mesh.cavities] == list(range(g.n_chambers))
    for cav in mesh.cavities:
        tris = cav.triangles
        directed = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
        # each directed edge exactly once, and its reverse exactly once
        assert len(np.unique(directed, axis=0)) == len(directed)
        assert {tuple(e) for e in directed.tolist()} == {tuple(e) for e in directed[:, ::-1].tolist()}
        assert all(tuple(t) in faces for t in np.sort(tris, axis=1).tolist())
        m, local = divmod(cav.chamber, g.chambers_per_module)
        z0, z1 = g.chamber_z_range(m)
        n = len(build_section(g, "coarse").loops[local])
        polygon = 0.5 * n * r_ci**2 * math.sin(2 * math.pi / n)
        expected = polygon * (z1 - z0)
        assert abs(enclosed_volume(mesh.nodes, tris) - expected) < 1e-9 * expected
        # normals point into the solid: lateral ones away from the chamber axis, caps along ∓z
        nrm = _tri_normals(mesh.nodes, tris)
        cen = mesh.nodes[tris].mean(axis=1)
        z = mesh.nodes[tris, 2]
        flat = np.ptp(z, axis=1) == 0
        radial = cen[~flat, :2] - centres[local]
        assert np.all(np.einsum("ij,ij->i", radial, nrm[~flat, :2]) > 0)
        assert np.allclose(nrm[~flat, 2], 0, atol=1e-12)
        assert np.all(nrm[flat & (z[:, 0] == z0), 2] < 0) and np.all(nrm[flat & (z[:, 0] == z1), 2] > 0)
        assert set(np.unique(z).tolist()) <= set(layer_planes(g, PRESETS["coarse"].dz).tolist())
        assert z.min() == z0 and z.max() == z1


def test_pairs_one_and_two_modules(mesh1: TetMesh, mesh2: TetMesh) -> None:
    assert [c.pair for c in mesh1.cavities] == [0, 1, 1, 2, 2, 0]
    assert len(mesh2.cavities) == 12
    assert [c.pair for c in mesh2.cavities] == [0, 1, 1, 2, 2, 0, 3, 4, 4, 5, 5, 3]
    assert [c.chamber for c in mesh2.cavities] == list(range(12))


def test_cavities_sit_at_their_chambers(mesh2: TetMesh) -> None:
    for cav in mesh2.cavities:
        ang = math.radians(G2.chamber_angle(cav.chamber))
        z = mesh2.nodes[cav.triangles, 2]
        lateral = np.unique(cav.triangles[np.ptp(z, axis=1) > 0])
        c = mesh2.nodes[lateral].mean(axis=0)
        r = 0.5 * G2.chamber_circle_diameter
        assert np.allclose(c[:2], r * np.array([math.cos(ang), math.sin(ang)]), atol=1e-9)
        assert (z.min(), z.max()) == G2.chamber_z_range(cav.chamber // 6)


# --- fibers ---------------------------------------------------------------------------------


@pytest.mark.parametrize("which", ["mesh1", "mesh2"])
def test_fibers_follow_the_chamber_loops(which: str, request: pytest.FixtureRequest) -> None:
    mesh = request.getfixturevalue(which)
    g = mesh.geometry
    f = mesh.fibers
    assert np.array_equal(f, np.unique(np.sort(f, axis=1), axis=0))  # canonical, no duplicates
    a, b = mesh.nodes[f[:, 0]], mesh.nodes[f[:, 1]]
    assert np.all(a[:, 2] == b[:, 2])  # in constant-z planes
    centres = chamber_centres(g)
    r_ci = g.chamber_inner_diameter / 2
    d = np.linalg.norm(a[:, None, :2] - centres[None], axis=2)
    owner = np.argmin(d, axis=1)
    assert np.allclose(d[np.arange(len(f)), owner], r_ci, rtol=1e-12)
    assert np.allclose(np.linalg.norm(b[:, :2] - centres[owner], axis=1), r_ci, rtol=1e-12)
    # every loop edge in every plane from one chamber end to the other, and nothing else
    zs = layer_planes(g, PRESETS["coarse"].dz)
    loops = build_section(g, "coarse").loops
    expected = 0
    for m in range(g.n_modules):
        z0, z1 = g.chamber_z_range(m)
        in_range = (a[:, 2] >= z0) & (a[:, 2] <= z1)
        planes = np.sum((zs >= z0) & (zs <= z1))
        expected += planes * sum(len(lp) for lp in loops)
        assert set(np.unique(a[in_range, 2]).tolist()) == set(zs[(zs >= z0) & (zs <= z1)].tolist())
    assert len(f) == expected
    edges = {
        tuple(e)
        for t in mesh.tets.tolist()
        for e in ((t[0], t[1]), (t[0], t[2]), (t[0], t[3]), (t[1], t[2]), (t[1], t[3]), (t[2], t[3]))
    }
    edges |= {(j, i) for i, j in edges}
    assert all(tuple(e) in edges for e in f.tolist())  # each fiber is a tet edge


# --- presets, cache, speed ------------------------------------------------------------------


def _section_and_layers(preset: str) -> tuple[int, int]:
    return len(build_section(G1, preset).triangles), len(layer_planes(G1, PRESETS[preset].dz)) - 1


def test_presets_are_ordered_and_coarse_is_small() -> None:
    assert list(PRESETS) == ["coarse", "medium", "default", "fine"]
    counts = {name: len(build_mesh(G1, name).tets) for name in ("coarse", "medium")}
    # brief: roughly 2k–6k; the 5 mm beam-frame planes (13 layers) put the floor near 7k
    assert 2000 <= counts["coarse"] <= 8000
    assert 20000 <= counts["medium"] <= 40000
    (s_m, l_m), (s_d, l_d), (s_f, l_f) = (_section_and_layers(p) for p in ("medium", "default", "fine"))
    # default: 2–3x medium's section triangles and 2x its layers (~5x the tets, 36k -> 179k)
    assert 2 <= s_d / s_m <= 3 and l_d == 2 * l_m
    # fine: default's section, half its layer thickness (here 5/7 mm for 5/4: 1.75x the layers)
    assert s_f == s_d and 1.7 <= l_f / l_d <= 2
    with pytest.raises(ConfigValueError):
        MeshPreset(max_area=-1, min_angle=20, circle_segments=8, dz=1)


def test_cache_returns_the_same_read_only_mesh(mesh1: TetMesh) -> None:
    assert build_mesh(G1, "coarse") is mesh1
    assert build_mesh(G1, PRESETS["coarse"]) is mesh1
    with pytest.raises(ValueError):
        mesh1.nodes[0, 0] = 1.0
    custom = MeshPreset(max_area=1.0, min_angle=25, circle_segments=8, dz=10.0)
    other = build_mesh(G1, custom)
    assert other is not mesh1 and len(other.cavities) == 6


def test_default_two_modules_is_fast() -> None:
    preset = PRESETS["default"]  # 358k tets
    t0 = time.perf_counter()
    section_of.__wrapped__(G2, preset)  # uncached section and extrusion
    mesh = extrude.__wrapped__(G2, preset)
    assert time.perf_counter() - t0 < 3.0
    assert tet_volumes(mesh.nodes, mesh.tets).min() > 0


def test_resolve_mesh(mesh1: TetMesh, tmp_path: Path) -> None:
    assert resolve_mesh(1, "coarse") is mesh1
    with pytest.raises(UserError, match="unknown mesh preset 'medum'"):
        resolve_mesh(1, "medum")
    with pytest.raises(UserError, match="not found"):
        resolve_mesh(1, str(tmp_path / "nope.vtu"))
    with pytest.raises(UserError, match="1 or 2"):
        resolve_mesh(3, "coarse")
    with pytest.raises(UserError, match="module"):
        resolve_mesh(1, "coarse", G2)
    path = export_vtu(mesh1, tmp_path / "m.vtu")
    assert np.array_equal(resolve_mesh(1, str(path)).tets, mesh1.tets)


def test_a_chamber_on_a_slot_is_refused_naming_the_field() -> None:
    # chambers at 60° k sit on the slots at 60°, 180°, 300°
    with pytest.raises(ConfigValueError, match="wall to the slot at 60°") as e:
        RobotGeometry(chamber_angles_deg=(0.0, 60.0, 120.0, 180.0, 240.0, 300.0))
    assert e.value.key == "chamber_circle_diameter"


# --- meshio I/O -----------------------------------------------------------------------------


def _assert_same(a: TetMesh, b: TetMesh) -> None:
    assert np.array_equal(a.nodes, b.nodes)
    assert np.array_equal(a.tets, b.tets)
    assert [(c.chamber, c.pair) for c in a.cavities] == [(c.chamber, c.pair) for c in b.cavities]
    for ca, cb in zip(a.cavities, b.cavities):
        assert np.array_equal(ca.triangles, cb.triangles)
    assert np.array_equal(a.fibers, b.fibers)
    assert np.array_equal(a.fixed, b.fixed)


@pytest.mark.parametrize("which", ["mesh1", "mesh2"])
def test_export_load_round_trip(which: str, request: pytest.FixtureRequest, tmp_path: Path) -> None:
    mesh = request.getfixturevalue(which)
    path = export_vtu(mesh, tmp_path / "robot.vtu")
    raw = meshio.read(path)
    assert [c.type for c in raw.cells] == ["tetra", "triangle"]
    assert np.all(raw.cell_data["chamber"][0] == -1) and np.all(raw.cell_data["pair"][0] == -1)
    assert np.array_equal(raw.point_data["fixed"] != 0, np.isin(np.arange(mesh.n_nodes), mesh.fixed))
    _assert_same(mesh, load_mesh(path, mesh.geometry))


def test_export_deformed(mesh1: TetMesh, tmp_path: Path) -> None:
    u = np.zeros_like(mesh1.nodes)
    u[:, 0] = 0.01 * mesh1.nodes[:, 2]
    path = export_vtu(mesh1, tmp_path / "def.vtu", displacement=u, point_data={"s": mesh1.nodes[:, 2]})
    raw = meshio.read(path)
    assert np.allclose(raw.points, mesh1.nodes + u)
    assert np.allclose(raw.point_data["displacement"], u)
    assert np.allclose(raw.point_data["s"], mesh1.nodes[:, 2])


def test_load_other_formats(mesh1: TetMesh, tmp_path: Path) -> None:
    # legacy VTK with the same cell data
    src = meshio.read(export_vtu(mesh1, tmp_path / "a.vtu"))
    meshio.write(tmp_path / "a.vtk", src, binary=True)
    _assert_same(mesh1, load_mesh(tmp_path / "a.vtk", G1))
    # gmsh with physical groups named chamber_<N>; pairs from the geometry
    tri = src.cells[1].data
    ch = src.cell_data["chamber"][1]
    phys = [np.full(len(mesh1.tets), 100, np.int64), (ch + 1).astype(np.int64)]
    field = {"solid": np.array([100, 3])} | {f"chamber_{c}": np.array([c + 1, 2]) for c in range(6)}
    g = meshio.Mesh(
        mesh1.nodes,
        [("tetra", mesh1.tets), ("triangle", tri)],
        cell_data={"gmsh:physical": phys, "gmsh:geometrical": phys},
        field_data=field,
    )
    meshio.write(tmp_path / "a.msh", g, file_format="gmsh22", binary=True)
    _assert_same(mesh1, load_mesh(tmp_path / "a.msh", G1))


def test_load_repairs_orientation_and_drops_unused_nodes(mesh1: TetMesh, tmp_path: Path) -> None:
    tets = np.array(mesh1.tets)
    tets[::3] = tets[::3][:, [1, 0, 2, 3]]
    tris = np.concatenate([c.triangles for c in mesh1.cavities])
    ch = np.concatenate([np.full(len(c.triangles), c.chamber) for c in mesh1.cavities])
    nodes = np.vstack([mesh1.nodes, [[100.0, 100.0, 100.0]]])  # a stray node
    first = ch == 0
    tris = tris.copy()
    tris[first] = tris[first][:, [0, 2, 1]]  # chamber 0 given inward
    meshio.write(
        tmp_path / "r.vtu",
        meshio.Mesh(nodes, [("tetra", tets), ("triangle", tris)], cell_data={"chamber": [np.full(len(tets), -1), ch]}),
    )
    m = load_mesh(tmp_path / "r.vtu", G1)
    vol = tet_volumes(m.nodes, m.tets)
    assert vol.min() > 0 and abs(vol.sum() - tet_volumes(mesh1.nodes, mesh1.tets).sum()) < 1e-9
    assert m.n_nodes == mesh1.n_nodes
    assert [c.pair for c in m.cavities] == [0, 1, 1, 2, 2, 0]
    assert all(enclosed_volume(m.nodes, c.triangles) > 0 for c in m.cavities)
    assert np.array_equal(m.fibers, mesh1.fibers)


def _write(path: Path, nodes, cells, cell_data=None) -> Path:  # type: ignore[no-untyped-def]
    meshio.write(path, meshio.Mesh(nodes, cells, cell_data=cell_data or {}))
    return path


def test_bad_files_raise_user_errors(mesh1: TetMesh, tmp_path: Path) -> None:
    tets = np.asarray(mesh1.tets)
    tris = np.concatenate([c.triangles for c in mesh1.cavities])
    ch = np.concatenate([np.full(len(c.triangles), c.chamber) for c in mesh1.cavities])
    nodes = np.asarray(mesh1.nodes)

    def tagged(t: np.ndarray, tr: np.ndarray, c: np.ndarray) -> dict:
        return {"chamber": [np.full(len(t), -1), c]}

    cases: list[tuple[Path, str]] = []
    (tmp_path / "garbage.vtu").write_text("this is not xml\n")
    cases.append((tmp_path / "garbage.vtu", "cannot read"))
    (tmp_path / "mesh.xyz123").write_text("1 2 3\n")
    cases.append((tmp_path / "mesh.xyz123", "cannot read"))
    cases.append((tmp_path / "missing.vtu", "not found"))
    cases.append((tmp_path, "not a file"))
    cases.append((_write(tmp_path / "tri.vtu", nodes, [("triangle", tris)]), "no linear tetra cells"))
    cases.append(
        (_write(tmp_path / "untagged.vtu", nodes, [("tetra", tets), ("triangle", tris)]), "no cavity triangles")
    )
    cases.append(
        (
            _write(
                tmp_path / "open.vtu", nodes, [("tetra", tets), ("triangle", tris[1:])], tagged(tets, tris[1:], ch[1:])
            ),
            "cavity of chamber 0 is not closed",
        )
    )
    flipped = tris.copy()
    flipped[0] = flipped[0][[0, 2, 1]]
    cases.append(
        (
            _write(tmp_path / "twisted.vtu", nodes, [("tetra", tets), ("triangle", flipped)], tagged(tets, tris, ch)),
            "not consistently oriented",
        )
    )
    bad = tets.copy()
    bad[0, 0] = len(nodes) + 5
    cases.append(
        (
            _write(
                tmp_path / "range.vtu",
                np.vstack([nodes] + [nodes[:1]] * 0),
                [("tetra", bad), ("triangle", tris)],
                tagged(bad, tris, ch),
            ),
            "out of range",
        )
    )
    badtri = tris.copy()
    badtri[0, 0] = -1
    cases.append(
        (
            _write(tmp_path / "range2.vtu", nodes, [("tetra", tets), ("triangle", badtri)], tagged(tets, tris, ch)),
            "out of range",
        )
    )
    cases.append(
        (
            _write(tmp_path / "chamber9.vtu", nodes, [("tetra", tets), ("triangle", tris)], tagged(tets, tris, ch + 3)),
            "chamber 6 does not exist",
        )
    )
    only0 = ch == 0
    cases.append(
        (
            _write(
                tmp_path / "onepair.vtu",
                nodes,
                [("tetra", tets), ("triangle", tris[only0])],
                tagged(tets, tris[only0], ch[only0]),
            ),
            "no cavity for pair(s) [1, 2]",
        )
    )
    flat = tets.copy()
    flat[5] = [flat[5, 0], flat[5, 0], flat[5, 1], flat[5, 2]]
    cases.append(
        (
            _write(tmp_path / "flat.vtu", nodes, [("tetra", flat), ("triangle", tris)], tagged(tets, tris, ch)),
            "degenerate",
        )
    )
    shifted = nodes + [0.0, 0.0, 10.0]
    cases.append(
        (
            _write(tmp_path / "noclamp.vtu", shifted, [("tetra", tets), ("triangle", tris)], tagged(tets, tris, ch)),
            "no node at z",
        )
    )
    # a cavity made of triangles that are not tet faces (another cavity's lateral wall, shifted up a layer)
    cav0 = mesh1.cavities[0].triangles
    layer = build_section(G1, "coarse").points.shape[0]
    moved = np.concatenate([tris[~only0], cav0 + 0])
    mch = np.concatenate([ch[~only0], np.zeros(len(cav0), int)])
    nodes_extra = np.vstack([nodes, nodes[np.unique(cav0)] + [0.0, 0.0, 0.5]])
    remap = np.arange(len(nodes))
    remap[np.unique(cav0)] = len(nodes) + np.arange(len(np.unique(cav0)))
    moved[-len(cav0) :] = remap[cav0]
    cases.append(
        (
            _write(
                tmp_path / "notfaces.vtu",
                nodes_extra,
                [("tetra", tets), ("triangle", moved)],
                {"chamber": [np.full(len(tets), -1), mch]},
            ),
            "belong to no tetrahedron",
        )
    )
    assert layer > 0
    quad = np.array([[0, 1, 2], [0, 3, 1], [1, 3, 2], [2, 3, 0]])
    picks = np.array([0, 40, 400, 900])  # a closed surface on mesh nodes that are far apart
    odd = np.concatenate([tris[~only0], picks[quad]])
    och = np.concatenate([ch[~only0], np.zeros(4, int)])
    cases.append(
        (
            _write(
                tmp_path / "notfaces2.vtu",
                nodes,
                [("tetra", tets), ("triangle", odd)],
                {"chamber": [np.full(len(tets), -1), och]},
            ),
            "not faces of the tetrahedra",
        )
    )
    for path, message in cases:
        with pytest.raises(UserError) as e:
            load_mesh(path, G1)
        text = str(e.value)
        assert message in text, (path, text)
        assert str(path) in text and "\n" not in text


def test_preset_specs_override_named_presets() -> None:
    import dataclasses

    assert get_preset("default:dz=1.5") == dataclasses.replace(PRESETS["default"], dz=1.5)
    assert get_preset(":circle_segments=16, max_area=0.2") == dataclasses.replace(
        PRESETS["default"], circle_segments=16, max_area=0.2
    )
    assert get_preset("fine") is PRESETS["fine"]
    mesh = resolve_mesh(1, "coarse:dz=4")
    assert np.diff(np.unique(mesh.nodes[:, 2])).max() <= 4.0 + 1e-12
    for bad, message in [
        ("coarse:dz=-1", "dz: must be positive"),
        ("coarse:foo=1", "'foo=1' is not key=value"),
        ("coarse:dz=x", "dz: 'x' is not a number"),
        ("huge:dz=1", "unknown mesh preset"),
    ]:
        with pytest.raises(UserError, match=message):
            resolve_mesh(1, bad)


def test_equal_area_polygons_give_the_exact_cavity_volume(mesh1: TetMesh) -> None:
    """`equal_area=1`: each cavity encloses π r² (z1 − z0), the cylinder's volume, on a coarse mesh
    whose inscribed hexagons miss 17 % of it; nothing else about the mesh changes."""
    g = mesh1.geometry
    mesh = resolve_mesh(1, "coarse:equal_area=1")
    r_ci = g.chamber_inner_diameter / 2
    z0, z1 = g.chamber_z_range(0)
    cylinder = math.pi * r_ci**2 * (z1 - z0)
    for cav, cav_inscribed in zip(mesh.cavities, mesh1.cavities):
        assert abs(enclosed_volume(mesh.nodes, cav.triangles) - cylinder) < 1e-9 * cylinder
        assert enclosed_volume(mesh1.nodes, cav_inscribed.triangles) < 0.9 * cylinder
    assert mesh.tets.shape == mesh1.tets.shape and np.array_equal(mesh.fibers, mesh1.fibers)
    assert tet_volumes(mesh.nodes, mesh.tets).min() > 0
    with pytest.raises(UserError, match="equal_area: 'maybe' is not 0, 1, true or false"):
        resolve_mesh(1, "coarse:equal_area=maybe")
