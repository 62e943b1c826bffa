"""No import circle anywhere in the package. The module import graph is built with grimp (the graph
builder of import-linter, which checks the layer contract in pyproject.toml) counting every import:
those inside functions and those under TYPE_CHECKING too (a function-level import hides a circle,
it does not break it; an annotation-only one still ties the two modules together). A circle is an
import a → b with a chain of imports from b back to a, between any two modules — siblings, modules
of different packages, or a package and one of its own modules (which the acyclic_siblings
contract, comparing siblings, does not see)."""

from __future__ import annotations

import grimp

PACKAGE = "softbot_cli"


def import_circles(graph: grimp.ImportGraph) -> list[tuple[str, ...]]:
    """Every import a → b that closes a circle, as the circle (a, b, …, a); [] for an acyclic graph."""
    circles: list[tuple[str, ...]] = []
    for a in sorted(graph.modules):
        for b in sorted(graph.find_modules_directly_imported_by(a)):
            if a == b:
                circles.append((a, a))
                continue
            back = graph.find_shortest_chain(importer=b, imported=a)
            if back is not None:
                circles.append((a, *back))
    return circles


def _graph(imports: list[tuple[str, str]]) -> grimp.ImportGraph:
    g = grimp.ImportGraph()
    for a, b in imports:
        g.add_import(importer=a, imported=b)
    return g


def test_the_circle_finder_finds_circles_of_every_length_and_kind():
    acyclic = [("p.a", "p.b"), ("p.b", "p.c"), ("p.a", "p.c"), ("p", "p.a")]
    assert import_circles(_graph(acyclic)) == []
    two = import_circles(_graph([*acyclic, ("p.c", "p.a")]))
    assert ("p.c", "p.a", "p.c") in two and ("p.a", "p.c", "p.a") in two
    three = import_circles(_graph([("p.a", "p.b"), ("p.b", "q.c"), ("q.c", "p.a")]))
    assert ("p.a", "p.b", "q.c", "p.a") in three and len(three) == 3
    package_and_module = import_circles(_graph([*acyclic, ("p.b", "p")]))  # p → p.a → p.b → p
    assert ("p.b", "p", "p.a", "p.b") in package_and_module
    assert import_circles(_graph([("p.a", "p.a")])) == [("p.a", "p.a")]


def test_the_package_has_no_import_circle():
    graph = grimp.build_graph(PACKAGE, include_external_packages=False, exclude_type_checking_imports=False)
    assert len(graph.modules) > 100  # the whole package was read
    circles = import_circles(graph)
    assert circles == [], "import circles:\n" + "\n".join(" → ".join(c) for c in circles)
