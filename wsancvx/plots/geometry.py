"""What the network map shows, computed from a scenario (no drawing here).

Voronoi cells
    The cells of the working actuators, clipped to the square ROI. Four far-away guard
    points make every cell finite; they never win a point of the ROI (each guard lies more
    than ten ROI sides from it), so clipping the finite cells to the ROI gives the exact
    clipped partition: the cells tile the ROI.

Coverage
    A POI is *unseen* when no sensor lies within r_s of it (C has a zero column) and
    *unreachable* when no actuator lies within r_a (B has a zero row), exactly as
    :meth:`wsancvx.scenario.Scenario.coverage` counts them.

Subsystem colours
    Subsystems that some actuator reaches get a colour of a colour-blind-safe palette;
    while there are no more of them than colours, each gets its own. Beyond that, each takes
    the colour whose nearest subsystem of the same colour is farthest away, so neighbours
    do not share one (and the map labels each coloured subsystem with its index).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
from matplotlib.path import Path
from matplotlib.transforms import Bbox
from scipy.spatial import Voronoi
from scipy.spatial.distance import cdist

from wsancvx.scenario import Scenario
from wsancvx.typing import FloatArray, IntArray

#: Paul Tol's "muted" qualitative scheme (colour-blind safe), without its pale grey.
SUBSYSTEM_PALETTE = (
    "#CC6677", "#332288", "#DDCC77", "#117733", "#88CCEE",
    "#882255", "#44AA99", "#999933", "#AA4499",
)
#: Colour of subsystems that no actuator reaches (they cannot be controlled).
UNCONTROLLED_COLOUR = "#BBBBBB"


def unseen_pois(scenario: Scenario) -> IntArray:
    """POIs with no sensor within r_s (strictly closer, as Table I's c_ij)."""
    distance = cdist(scenario.poi_xy, scenario.sensor_xy)
    return np.flatnonzero(~np.any(distance < scenario.config.r_s, axis=1)).astype(np.int64)


def unreachable_pois(scenario: Scenario) -> IntArray:
    """POIs with no actuator within r_a (strictly closer, as Table I's b_ij)."""
    distance = cdist(scenario.poi_xy, scenario.actuator_xy)
    return np.flatnonzero(~np.any(distance < scenario.config.r_a, axis=1)).astype(np.int64)


def idle_sensors(scenario: Scenario) -> IntArray:
    """Sensors with no POI within r_s (they take no reading and send no report)."""
    return np.flatnonzero(np.diff(scenario.C.indptr) == 0).astype(np.int64)


def voronoi_cells(
    points: FloatArray, side: float, failed: Iterable[int] = ()
) -> dict[int, FloatArray]:
    """Voronoi cells of the working points, clipped to the square [0, side]².

    Parameters
    ----------
    points
        Positions, shape (n, 2), inside the square.
    side
        Side of the square (m).
    failed
        Indices left out of the partition (failed actuators).

    Returns
    -------
    dict
        Index of each working point → the vertices of its clipped cell (closed polygon,
        shape (m, 2), first vertex repeated last).
    """
    failed_set = {int(i) for i in failed}
    alive = [i for i in range(len(points)) if i not in failed_set]
    if not alive:
        return {}
    centre = side / 2.0
    far = 10.0 * side
    guards = np.array([[centre - far, centre], [centre + far, centre],
                       [centre, centre - far], [centre, centre + far]])
    diagram = Voronoi(np.vstack([points[alive], guards]))
    box = Bbox([[0.0, 0.0], [side, side]])
    cells: dict[int, FloatArray] = {}
    for position, index in enumerate(alive):
        region = diagram.regions[diagram.point_region[position]]
        if -1 in region or not region:  # cannot happen with the guards; kept for safety
            continue
        polygon = diagram.vertices[region]
        clipped = Path(np.vstack([polygon, polygon[:1]]), closed=True).clip_to_bbox(box)
        vertices = np.asarray(clipped.vertices, dtype=np.float64)
        if vertices.size:
            cells[index] = vertices
    return cells


def polygon_area(vertices: FloatArray) -> float:
    """Area of a simple polygon (shoelace formula; the closing vertex may be repeated)."""
    x, y = vertices[:, 0], vertices[:, 1]
    return float(abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) / 2.0)


def controlled_subsystems(scenario: Scenario) -> list[int]:
    """Indices of the subsystems at least one actuator reaches."""
    return [sub.index for sub in scenario.subsystems if len(sub.actuators)]


def subsystem_colours(
    scenario: Scenario, palette: Sequence[str] = SUBSYSTEM_PALETTE
) -> dict[int, str]:
    """A colour per subsystem (see the module docstring for the rule).

    Returns
    -------
    dict
        Subsystem index → colour; subsystems no actuator reaches get
        :data:`UNCONTROLLED_COLOUR`.
    """
    colours = {sub.index: UNCONTROLLED_COLOUR for sub in scenario.subsystems}
    controlled = controlled_subsystems(scenario)
    # Largest first: big subsystems are the ones a reader follows across the map.
    controlled.sort(key=lambda i: (-len(scenario.subsystems[i].states), i))
    chosen: dict[int, int] = {}
    for i in controlled:
        pois = scenario.poi_xy[scenario.subsystems[i].states]
        nearest = np.full(len(palette), np.inf)
        for j, colour in chosen.items():
            gap = float(cdist(pois, scenario.poi_xy[scenario.subsystems[j].states]).min())
            nearest[colour] = min(nearest[colour], gap)
        # argmax keeps the first of equal candidates: unused colours in palette order.
        chosen[i] = int(np.argmax(nearest))
    for i, colour in chosen.items():
        colours[i] = palette[colour]
    return colours
