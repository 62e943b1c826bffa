"""Tetrahedral mesh of the robot (docs/design.md §4).

`TetMesh` (tetmesh.py) is the data every model works on. Generation: cross-section
triangulation with `triangle` (section.py), layered extrusion, cavity surfaces and fiber loops
(extrude.py), quadratic elevation (quadratic.py); presets.py names resolutions, resolve.py turns a
`--mesh` argument into a mesh, io.py reads and writes meshio files.
Lengths in mm.

Licence note: the `triangle` package bundles J. R. Shewchuk's Triangle library, which is free for
research and non-commercial use but NOT for commercial use without the author's permission.

Generation, step by step
------------------------
1. Cross-section (`build_section`). One 60° sector (angle 0…60°: chamber 0 at 30°, half of the
   slot at 60°) is triangulated with Triangle (switches ``p q<min_angle> a<max_area> A YY``); it is
   mirrored about the 60° line and the pair is rotated by 120° and 240°, so the section node set has
   the exact D3 symmetry of the design (3-fold rotation and mirror lines through the slots).
   Boundaries are polygons: a circle of radius r gets at least ``circle_segments`` segments over
   its full turn and no segment longer than the edge ``h`` of an equilateral triangle of area
   ``max_area``; arcs get their proportional share. ``YY`` forbids Triangle from splitting any
   segment, so every chamber (D_ci) and fiber-wall (D_co) polygon keeps exactly its vertices and
   the sector rays match the neighbouring copies. The lumen and the three slots form ONE hole whose
   outline is lumen arcs and slot arcs meeting at the shared intersection points. The D_co circles
   are internal segments (the mesh conforms to the fiber-reinforced wall); the chamber disks
   (D_ci) are regions with their own marker.
2. Layers (`layer_planes`): every `RobotGeometry.breakpoints_z()` value is a plane, and each gap
   between breakpoints is split uniformly into ceil(gap / dz) layers.
3. Extrusion (`build_mesh`): each layer holds prisms over the solid triangles, and over the chamber
   triangles only when the layer lies outside its module's chamber z-range (the 2 mm caps). Nodes
   are numbered layer by layer (index = layer · n_section + section index), so a node is always
   numbered below the node above it. Each lateral quad face is split by the diagonal through its
   smallest global index (bottom node of the smaller section index → top node of the other);
   with the triangle's section indices sorted i < j < k the prism splits into
   [i_b j_b k_b k_t], [i_b j_b k_t j_t], [i_b j_t k_t i_t], which uses exactly those diagonals,
   so neighbouring prisms match (conforming mesh). Tets are reordered to positive volume, nodes no
   tet uses are dropped, the rest renumbered in order (which keeps the diagonal rule valid).
4. Cavities: lateral wall quads on the chamber polygon over the chamber z-range, split with the
   same diagonals (so the triangles are tet faces), plus the chamber triangles of the two end
   planes. Normals (right-hand rule) point out of the cavity, into the solid.
5. Fibers: the edges of every chamber polygon in every plane from the chamber's bottom end to its
   top end, inclusive. Fixed nodes: z ≤ 0 (the clamp holds the lowest 5 mm of module 1).

Meshes are cached in-process (`functools.lru_cache` on the frozen geometry and preset); the
arrays of a `TetMesh` returned by `build_mesh` are read-only so the cached copy cannot be altered.

File import (`load_mesh`) accepts any tetrahedral mesh meshio reads; see its docstring for the
tagging of cavity surfaces. `export_vtu` writes exactly that format, so export → load round-trips.
"""
