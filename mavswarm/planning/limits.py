"""The sizes the planners support, checked before any work (``docs/robustness.md``).

The planners run on a 1 m lattice (one cell per tick, the paper's setting) of at most
:data:`MAX_CELLS` cells, with at most :data:`MAX_POIS` PoI and :data:`MAX_CELL_POIS` cells x PoI
(every PoI gets a wavefront field over the whole lattice, 8 bytes a cell); a bigger area is
refused with the lattice resolution it would need. Every command that runs the planners
(``mavswarm plan``, ``mavswarm mission plan``) calls :func:`check_lattice` first.
"""

from __future__ import annotations

import math

from mavswarm.errors import InputError
from mavswarm.scenario import Scenario

MAX_CELLS = 250_000  #: 500 x 500 m in 2D, 63 x 63 x 63 m in 3D
MAX_POIS = 200
MAX_CELL_POIS = 25_000_000  #: about 0.5 GB of wavefront fields


def lattice_cells(s: Scenario) -> tuple[int, tuple[float, ...]]:
    """(cells of the scenario's 1 m lattice, the area's extent per axis in metres)."""
    ext = tuple(s.area_max_m[i] - s.area_min_m[i] for i in range(s.dims))
    return math.prod(max(1, math.ceil(e - 1e-9)) for e in ext), ext


def check_lattice(s: Scenario) -> None:
    """Refuse, at once, a scenario bigger than the 1 m lattice the planners support
    (:data:`MAX_CELLS`, :data:`MAX_POIS`, :data:`MAX_CELL_POIS`)."""
    cells, ext = lattice_cells(s)
    if cells > MAX_CELLS:
        res = (cells / MAX_CELLS) ** (1 / s.dims)
        need = math.ceil(res * 10) / 10
        extent = " x ".join(f"{e:g}" for e in ext)
        raise InputError(
            f"the area ({extent} m) is {cells:,} cells on the planners' 1 m lattice; "
            f"the planners support at most {MAX_CELLS:,} cells (500 x 500 m in 2D, 63 x 63 x "
            f"63 m in 3D). This area needs a lattice of {need:g} m per cell to fit: scale the "
            f"scenario down by {need:g} (the planners move one cell per tick)",
            source=s.source,
            field="area",
        )
    if len(s.pois) > MAX_POIS:
        raise InputError(
            f"{len(s.pois)} PoI; the planners support at most {MAX_POIS}",
            source=s.source,
            field="pois",
        )
    if cells * len(s.pois) > MAX_CELL_POIS:
        raise InputError(
            f"{len(s.pois)} PoI on {cells:,} cells need {cells * len(s.pois):.3g} cells of "
            f"wavefront fields; the planners support at most {MAX_CELL_POIS:.3g} (e.g. "
            f"{MAX_CELL_POIS // cells} PoI on this area)",
            source=s.source,
            field="pois",
        )
