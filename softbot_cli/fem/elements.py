"""Rest data of a mesh's elements: linear (4-node) or quadratic (10-node) tetrahedra."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from softbot_cli.fem.quadratic import tet10_rest
from softbot_cli.fem.tet import TetRest, tet_rest


def rest_data(nodes: NDArray[np.float64], tets: NDArray[np.int64]) -> TetRest:
    """TetRest of linear (M, 4) or 10-node (M, 10) tetrahedra."""
    if tets.shape[1] == 10:
        return tet10_rest(nodes, tets)
    return tet_rest(nodes, tets)
