"""The global planner: the path the simulated user is shown, every control step.

Two backends share one small interface (:class:`Planner`):

* :class:`GridPlanner` (``planner.backend: grid``, the default): a navigation
  field from the goal over an occupancy grid of the scenario, like ROS'
  ``global_planner``. The field (cost-to-go of every cell) is one
  ``scipy.sparse.csgraph.dijkstra`` run over a 16-connected grid graph
  (the 8 neighbours plus the 8 knight moves, so straight lines are
  resolved to within ~2.7 % and 11 degrees instead of 8 % and 22 degrees);
  a soft cost near obstacles keeps paths in the middle of corridors and
  doorways. A look-up then walks down the field's interpolated gradient:
  :meth:`GridPlanner.plan` costs ~15 us.
* :class:`OmplPlanner` (``planner.backend: ompl``): one OMPL plan in SE(2)
  (Reeds-Shepp, Dubins or plain SE(2) curves) at construction, then
  projections onto that fixed path.

Both plan for a point (the pose's ``x, y``) against the scenario's static
obstacles inflated by :attr:`harness.scenario.Scenario.inflation` (half the
chair width plus a margin, 0.375 m by default) on an :class:`OccupancyGrid`.

Units are SI (metres, radians); grid arrays are indexed ``[iy, ix]`` (row =
y) with cell centres at ``origin + (i + 0.5) * resolution``.
"""

from __future__ import annotations

import logging
import math
from array import array
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from harness.errors import ConfigError
from harness.grid import (
    _MOVES,
    LETHAL_COST,
    PLAN_POINTS,
    PLAN_SPACING,
    PREVIEW_POINTS,
    PREVIEW_SPACING,
    OccupancyGrid,
    _darray,
    _edge_weights,
    _graph_structure,
    box_signed_distance,
    circle_signed_distance,
)

if TYPE_CHECKING:  # pragma: no cover
    from harness.scenario import Scenario

_log = logging.getLogger(__name__)


@runtime_checkable
class Planner(Protocol):
    """The interface both backends implement (:class:`GridPlanner`, :class:`OmplPlanner`).

    Every method takes a position ``(x, y)`` [m] in the world frame (the
    chair's pose point) and is meant to be called every control step unless
    said otherwise.

    Attributes:
        scenario: the scenario planned for.
        grid: its :class:`OccupancyGrid`.
        goal: ``(x, y)`` of the goal [m].
    """

    scenario: Scenario
    grid: OccupancyGrid
    goal: tuple[float, float]

    def plan(self, x: float, y: float) -> np.ndarray:
        """The next :data:`PLAN_POINTS` waypoints, :data:`PLAN_SPACING` apart; array (10, 2) [m].

        The first lies 2 cm ahead of the position along the path; near the
        goal the remaining waypoints repeat the goal.
        """
        ...

    def preview(self, x: float, y: float) -> np.ndarray:
        """:data:`PREVIEW_POINTS` waypoints :data:`PREVIEW_SPACING` apart (2 m); array (8, 2) [m]."""
        ...

    def remaining_path(self, x: float, y: float) -> np.ndarray:
        """The whole path from the position to the goal, array (n, 2) [m], ending at the goal.

        Points about a grid cell apart or closer; costs milliseconds, so call it on demand.
        """
        ...

    def remaining_length(self, x: float, y: float) -> float:
        """Length of the path from the position to the goal [m]; ``inf`` when unreachable."""
        ...

    def is_free(self, x: float, y: float) -> bool:
        """True when the position is outside every inflated obstacle (grid look-up)."""
        ...

    def obstacle_distance(self, x: float, y: float) -> float:
        """Distance from the position to the nearest obstacle surface [m] (grid look-up)."""
        ...

    def reachable(self, x: float, y: float) -> bool:
        """True when the goal can be reached from the position without entering inflated obstacles."""
        ...

    def update_dynamic(self, circles: np.ndarray | None) -> None:
        """Take the moving obstacles into account, as discs: array (n, 3) ``x, y, radius`` [m]."""
        ...


class _GridLookups:
    """The grid look-ups both backends share."""

    grid: OccupancyGrid

    def is_free(self, x: float, y: float) -> bool:
        """True when the position is outside every inflated obstacle (grid look-up)."""
        return self.grid.is_free(x, y)

    def obstacle_distance(self, x: float, y: float) -> float:
        """Distance from the position to the nearest obstacle surface [m] (bilinear grid look-up)."""
        return self.grid.obstacle_distance(x, y)


class GridPlanner(_GridLookups):
    """Navigation field from the goal over the inflated occupancy grid.

    The cost of crossing a free cell is ``1 + cost_weight * exp(-(d - inflation) / cost_decay)``
    per metre (``d`` its obstacle distance), so paths keep to the middle of
    corridors and doorways; a lethal cell costs :data:`LETHAL_COST` per
    metre and a blocked one is impassable. ``T``, the cost-to-go of every
    cell, comes from one Dijkstra run from the goal cell over the
    16-connected grid graph (the whole field: ~60-100 ms for 400 x 400
    cells on a busy 2-core machine, about half of it Dijkstra). The
    descent direction of every cell (``-grad T`` by finite differences
    among neighbours no worse than the cell itself; the Dijkstra
    predecessor where that points at a lethal neighbour) is precomputed;
    a look-up walks down its bilinear interpolation in straight steps of
    at most a cell and heads straight for the goal in the last 2 cells.
    A walk that starts in a free cell never steps into a lethal one: next
    to lethal cells it interpolates among the free corners only, and where
    a step would still leave free space it heads for a free neighbour
    closer to the goal instead (:meth:`_stay_free`).

    From a lethal position (chair pressed against a wall) the walk first
    leaves the inflated zone the shortest way. Where no path avoids the
    inflated obstacles (a moving obstacle blocks the only corridor) the
    plan still leads the least-lethal way, :meth:`reachable` is ``False``
    and :meth:`remaining_length` is ``inf``; where no path exists at all
    (behind static obstacles) the plan repeats the position.

    Attributes:
        cost_to_go: array (ny, nx): ``T`` [cost-weighted m], ``inf`` where unreachable.
        free: bool array (ny, nx): not lethal.
        connected: bool array (ny, nx): free and connected to the goal through free cells.
    """

    def __init__(
        self,
        scenario: Scenario,
        *,
        cost_weight: float = 2.0,
        cost_decay: float = 0.25,
        grid: OccupancyGrid | None = None,
    ) -> None:
        """Build the grid and the navigation field.

        Args:
            scenario: the scenario.
            cost_weight: extra cost per metre at the inflation radius (dimensionless).
            cost_decay: decay length of the extra cost away from it [m].
            grid: reuse an already built grid of the same scenario.
        """
        self.scenario = scenario
        self.grid = grid if grid is not None else OccupancyGrid(scenario, exact_range=6 * cost_decay)
        self.cost_weight = float(cost_weight)
        self.cost_decay = float(cost_decay)
        self.goal = (float(scenario.goal.x), float(scenario.goal.y))
        g = self.grid
        ny, nx = g.shape
        self._nx, self._ny = nx, ny
        self._x0, self._y0 = g.origin
        self._res = g.resolution
        self._inv = 1.0 / g.resolution
        self._direct = 2.0 * g.resolution
        self._goal_cell = g.cell(*self.goal)
        self._indices, self._indptr = _graph_structure(ny, nx)
        self._w = np.empty((ny, nx, len(_MOVES)))
        self._cost: np.ndarray | None = None  # the cell costs self._w was computed from
        self._build()

    # -- field ---------------------------------------------------------------

    def update_dynamic(self, circles: np.ndarray | None) -> None:
        """Add moving obstacles as temporary lethal discs and rebuild the field.

        Nothing is rebuilt when the discs are exactly those of the last call.
        A rebuild recomputes the edge weights only around the cells whose
        cost changed, then runs the whole Dijkstra again (the cost-to-go of
        any cell may change); ~6 ms on a 240 x 60 grid, ~60-100 ms for
        400 x 400 cells.

        Args:
            circles: array (n, 3): ``x, y, radius`` [m] of the moving
                obstacles now; replaces the previous set; ``None`` or empty
                restores the static field.
        """
        c = np.zeros((0, 3)) if circles is None else np.asarray(circles, dtype=float).reshape(-1, 3)
        if c.shape == self.grid.dynamic.shape and np.array_equal(c, self.grid.dynamic):
            return  # nothing moved
        self.grid.set_dynamic(c)
        self._build()

    def _build(self) -> None:
        from scipy.sparse import csr_matrix
        from scipy.sparse.csgraph import dijkstra

        g = self.grid
        ny, nx = g.shape
        res = self._res
        d = g.distance
        free = ~g.lethal
        cost = np.where(
            free,
            1.0
            + self.cost_weight * np.exp(-(np.maximum(d, g.lethal_threshold) - g.inflation) / self.cost_decay),
            LETHAL_COST,
        )
        cost[g.blocked] = np.inf
        gy, gx = self._goal_cell
        if not np.isfinite(cost[gy, gx]):
            cost[gy, gx] = LETHAL_COST  # a source anyway; feasibility reports it
        w = self._w
        prev = self._cost
        if prev is None:
            _edge_weights(cost, res, w)
        else:
            # Only the moves that touch a cell whose cost changed (a moving obstacle's
            # neighbourhood) change weight: recompute those, in one window.
            rows, cols = np.nonzero(cost != prev)
            if rows.size:
                r0, r1 = int(rows.min()), int(rows.max()) + 1
                _edge_weights_window(cost, res, w, r0, r1, int(cols.min()), int(cols.max()) + 1)
        self._cost = cost
        graph = csr_matrix((w.reshape(-1), self._indices, self._indptr), shape=(nx * ny, nx * ny))
        src = gy * nx + gx
        t, pred = dijkstra(graph, directed=True, indices=src, return_predecessors=True)
        t = t.reshape(ny, nx)
        pred = pred.astype(np.int64)
        self.cost_to_go = t
        self.free = free
        finite = np.isfinite(t)

        # Which free cells reach the goal through free cells (8-connected, like the graph).
        labels = g.labels()
        good_labels = g.components_near(*self.goal)
        if not good_labels:
            # Goal deep inside the inflation: the free region its cheapest way out enters.
            tf = np.where(free, t, np.inf)
            k = int(np.argmin(tf))
            if np.isfinite(tf.flat[k]):
                good_labels = {int(labels.flat[k])}
        good_labels.discard(0)
        connected = np.isin(labels, list(good_labels)) & free & finite
        self.connected = connected

        # Descent directions: -grad T among usable neighbours (finite, no worse tier).
        tier = np.where(free, 0, 1)
        tier[g.blocked] = 2
        tt = np.where(finite, t, 0.0)
        gxa = np.zeros((ny, nx))
        gya = np.zeros((ny, nx))
        for axis, out in ((1, gxa), (0, gya)):
            n_ax = t.shape[axis]
            lo = [slice(None), slice(None)]
            hi = [slice(None), slice(None)]
            lo[axis] = slice(0, n_ax - 1)
            hi[axis] = slice(1, n_ax)
            lo_, hi_ = tuple(lo), tuple(hi)
            # forward difference T[i+1] - T[i], usable for cell i (and for cell i+1 as backward)
            diff = tt[hi_] - tt[lo_]
            ok_fwd = np.zeros((ny, nx), dtype=bool)  # cell i may use i+1
            ok_bwd = np.zeros((ny, nx), dtype=bool)  # cell i may use i-1
            fwd = np.zeros((ny, nx))
            bwd = np.zeros((ny, nx))
            both = finite[hi_] & finite[lo_]
            ok_fwd[lo_] = both & (tier[hi_] <= tier[lo_])
            ok_bwd[hi_] = both & (tier[lo_] <= tier[hi_])
            fwd[lo_] = diff
            bwd[hi_] = diff
            out[...] = np.where(
                ok_fwd & ok_bwd, 0.5 * (fwd + bwd), np.where(ok_fwd, fwd, np.where(ok_bwd, bwd, 0.0))
            )
        norm = np.hypot(gxa, gya)
        # Fallback where the gradient vanishes: towards the Dijkstra predecessor.
        flat_pred = pred
        has_pred = flat_pred >= 0
        pidx = np.where(has_pred, flat_pred, np.arange(nx * ny))
        px = (pidx % nx - np.arange(nx * ny) % nx).reshape(ny, nx).astype(float)
        py = (pidx // nx - np.arange(nx * ny) // nx).reshape(ny, nx).astype(float)
        pn = np.hypot(px, py)
        small = (norm <= 1e-12) | ~finite
        with np.errstate(invalid="ignore", divide="ignore"):
            ux = np.where(small, np.where(pn > 0, px / pn, 0.0), -gxa / norm)
            uy = np.where(small, np.where(pn > 0, py / pn, 0.0), -gya / norm)
        # A free cell whose direction points at a lethal neighbour (a channel one cell
        # wide, or only diagonally connected) follows its predecessor instead.
        ox = np.where(ux > 0.3827, 1, np.where(ux < -0.3827, -1, 0))
        oy = np.where(uy > 0.3827, 1, np.where(uy < -0.3827, -1, 0))
        fpad = np.zeros((ny + 2, nx + 2), dtype=bool)
        fpad[1:-1, 1:-1] = free
        jy, jx = np.indices((ny, nx))
        ahead_free = fpad[jy + 1 + oy, jx + 1 + ox]
        bad = free & ~ahead_free & (pn > 0)
        with np.errstate(invalid="ignore", divide="ignore"):
            ux = np.where(bad, px / pn, ux)
            uy = np.where(bad, py / pn, uy)
        ux[~finite] = 0.0
        uy[~finite] = 0.0
        ux[gy, gx] = 0.0
        uy[gy, gx] = 0.0
        self._ux = _darray(ux)
        self._uy = _darray(uy)
        self._free = array("b", free.reshape(-1).astype(np.int8).tobytes())
        # safe[a]: the 4 x 4 cells around the bilinear square with corner a are all free,
        # so a step of at most one cell from inside that square cannot reach a lethal cell.
        pad = np.zeros((ny + 3, nx + 3), dtype=bool)
        pad[1 : ny + 1, 1 : nx + 1] = free
        safe = np.ones((ny, nx), dtype=bool)
        for dy in range(4):
            for dx in range(4):
                safe &= pad[dy : dy + ny, dx : dx + nx]
        self._safe = array("b", safe.reshape(-1).astype(np.int8).tobytes())
        self._conn = array("b", connected.reshape(-1).astype(np.int8).tobytes())
        self._pred = pred
        self._predl = array("q", pred.astype(np.int64).tobytes())
        self._length = array("d", bytes(8 * nx * ny))  # memo of path lengths; 0 = unknown
        self._known = bytearray(nx * ny)
        self._nearest_free: np.ndarray | None = None
        self._finite = array("b", finite.reshape(-1).astype(np.int8).tobytes())

    # -- the walk ------------------------------------------------------------

    def _walk(self, x: float, y: float, h: float, n: int, every: int) -> list[tuple[float, float]]:
        """Walk down the field from ``(x, y)`` in ``n * every`` straight steps of ``h <= resolution`` [m].

        Returns the ``n`` points after every ``every`` steps: the goal once
        it is reached, the last point where the walk stalls (unreachable).
        """
        x0, y0, inv, nx, ny = self._x0, self._y0, self._inv, self._nx, self._ny
        ux, uy, free, safe = self._ux, self._uy, self._free, self._safe
        gx, gy = self.goal
        direct2 = self._direct * self._direct
        fxmax = nx - 1.000001
        fymax = ny - 1.000001
        px, py = float(x), float(y)
        total = n * every
        reach = total * h + self._direct
        near_goal = (gx - px) * (gx - px) + (gy - py) * (gy - py) <= reach * reach
        ci = int((px - x0) * inv) if px >= x0 else 0
        cj = int((py - y0) * inv) if py >= y0 else 0
        guard = free[(cj if cj < ny else ny - 1) * nx + (ci if ci < nx else nx - 1)]
        out: list[tuple[float, float]] = []
        k = 0
        while k < total:
            k += 1
            if near_goal:
                ex = gx - px
                ey = gy - py
                dg2 = ex * ex + ey * ey
                if dg2 <= direct2:
                    dg = math.sqrt(dg2)
                    if dg <= h:
                        px, py = gx, gy
                        if k % every == 0:
                            out.append((px, py))
                        break
                    px += h * ex / dg
                    py += h * ey / dg
                    if k % every == 0:
                        out.append((px, py))
                    continue
            fx = (px - x0) * inv - 0.5
            fy = (py - y0) * inv - 0.5
            fx = 0.0 if fx < 0.0 else (fxmax if fx > fxmax else fx)
            fy = 0.0 if fy < 0.0 else (fymax if fy > fymax else fy)
            ix = int(fx)
            iy = int(fy)
            tx = fx - ix
            ty = fy - iy
            a = iy * nx + ix
            b = a + nx
            u0 = ux[a]
            u2 = ux[b]
            r0 = u0 + tx * (ux[a + 1] - u0)
            vx = r0 + ty * (u2 + tx * (ux[b + 1] - u2) - r0)
            u0 = uy[a]
            u2 = uy[b]
            r0 = u0 + tx * (uy[a + 1] - u0)
            vy = r0 + ty * (u2 + tx * (uy[b + 1] - u2) - r0)
            if guard and not safe[a]:
                # Near lethal cells: interpolate among the free corners only (their
                # neighbours' escape directions would pull a narrow channel's walk back).
                f0 = free[a]
                f1 = free[a + 1]
                f2 = free[b]
                f3 = free[b + 1]
                if not (f0 and f1 and f2 and f3):
                    w0 = (1.0 - tx) * (1.0 - ty) * f0
                    w1 = tx * (1.0 - ty) * f1
                    w2 = (1.0 - tx) * ty * f2
                    w3 = tx * ty * f3
                    wx = w0 * ux[a] + w1 * ux[a + 1] + w2 * ux[b] + w3 * ux[b + 1]
                    wy = w0 * uy[a] + w1 * uy[a + 1] + w2 * uy[b] + w3 * uy[b + 1]
                    if wx * wx + wy * wy > 1e-18:
                        vx = wx
                        vy = wy
            vn = math.sqrt(vx * vx + vy * vy)
            if vn < 1e-9:
                ci = int((px - x0) * inv) if px >= x0 else 0
                cj = int((py - y0) * inv) if py >= y0 else 0
                c = (cj if cj < ny else ny - 1) * nx + (ci if ci < nx else nx - 1)
                vx = ux[c]
                vy = uy[c]
                vn = math.sqrt(vx * vx + vy * vy)
                if vn < 1e-9:
                    break  # no way on: unreachable
            qx = px + h * vx / vn
            qy = py + h * vy / vn
            if not (guard and safe[a]):
                ci = int((qx - x0) * inv) if qx >= x0 else 0
                cj = int((qy - y0) * inv) if qy >= y0 else 0
                c = (cj if cj < ny else ny - 1) * nx + (ci if ci < nx else nx - 1)
                if free[c]:
                    guard = 1
                elif guard:
                    qx, qy = self._stay_free(px, py, h)
            px = qx
            py = qy
            if k % every == 0:
                out.append((px, py))
        while len(out) < n:
            out.append((px, py))
        return out

    def _stay_free(self, px: float, py: float, h: float) -> tuple[float, float]:
        """A step of ``h`` [m] from ``(px, py)`` (in a free cell) that ends in a free cell.

        Used where the interpolated gradient would step into a lethal cell:
        head for the centre of the Dijkstra predecessor of the current cell,
        else of the free neighbour nearest the goal that a full step reaches
        without leaving free cells; failing all (a diagonal move past a
        corner), go to the current cell's centre first and on from there
        along the predecessor edge (the chord is then shorter than ``h``).
        """
        x0, y0, res, nx, ny = self._x0, self._y0, self._res, self._nx, self._ny
        iy, ix = self.grid.cell(px, py)
        c = iy * nx + ix
        p = self._predl[c]
        if p < 0:
            return px, py
        tx = x0 + (p % nx + 0.5) * res
        ty = y0 + (p // nx + 0.5) * res
        ex, ey = tx - px, ty - py
        dn = math.hypot(ex, ey)
        if dn > 1e-12:
            qx, qy = px + h * ex / dn, py + h * ey / dn
            qi, qj = self.grid.cell(qx, qy)
            if self._free[qi * nx + qj]:
                return qx, qy
        # A full step towards a neighbour that is closer to the goal and keeps to free cells.
        t = self.cost_to_go
        tc = t[iy, ix]
        options = []
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                jy, jx = iy + dy, ix + dx
                if not (dy or dx) or not (0 <= jy < ny and 0 <= jx < nx):
                    continue
                if self._free[jy * nx + jx] and t[jy, jx] < tc:
                    options.append((t[jy, jx], jy, jx))
        for _, jy, jx in sorted(options):
            ex = x0 + (jx + 0.5) * res - px
            ey = y0 + (jy + 0.5) * res - py
            dn = math.hypot(ex, ey)
            if dn > 1e-12:
                qx, qy = px + h * ex / dn, py + h * ey / dn
                qi, qj = self.grid.cell(qx, qy)
                if self._free[qi * nx + qj]:
                    return qx, qy
        # Else via the centre of the current cell, then along the predecessor edge.
        cx = x0 + (ix + 0.5) * res
        cy = y0 + (iy + 0.5) * res
        ex, ey = cx - px, cy - py
        dn = math.hypot(ex, ey)
        if dn >= h:
            return px + h * ex / dn, py + h * ey / dn
        rest = h - dn
        ex, ey = tx - cx, ty - cy
        dn = math.hypot(ex, ey)
        return cx + rest * ex / dn, cy + rest * ey / dn

    def plan(self, x: float, y: float) -> np.ndarray:
        """The next 10 waypoints 2 cm apart, from 2 cm ahead of ``(x, y)``; array (10, 2) [m].

        Near the goal the waypoints collapse onto it; where the goal cannot
        be reached at all they repeat the position. ~15 us.
        """
        return np.array(self._walk(x, y, PLAN_SPACING, PLAN_POINTS, 1))

    def preview(self, x: float, y: float) -> np.ndarray:
        """8 waypoints 0.25 m apart along the same path; array (8, 2) [m]. ~50 us."""
        every = max(1, int(math.ceil(PREVIEW_SPACING / self._res - 1e-9)))
        return np.array(self._walk(x, y, PREVIEW_SPACING / every, PREVIEW_POINTS, every))

    def remaining_path(self, x: float, y: float) -> np.ndarray:
        """The path from ``(x, y)`` to the goal, array (n, 2) [m], ~one cell apart.

        Starts at ``(x, y)`` and ends at the goal; only ``[(x, y)]`` where
        the goal cannot be reached at all. Costs ~1 ms per 10 m.
        """
        h = self._res
        pts = [(float(x), float(y))]
        cx, cy = float(x), float(y)
        length = self._chain_length(x, y)
        if math.isfinite(length):
            budget = int(2.0 * length / h) + 200
        else:
            budget = 4 * (self._nx + self._ny)
        steps = 0
        while steps < budget:
            chunk = self._walk(cx, cy, h, 64, 1)
            steps += 64
            for p in chunk:
                if p != pts[-1]:
                    pts.append(p)
            if chunk[-1] == self.goal or chunk[-1] == chunk[-2]:
                break  # arrived, or stalled
            cx, cy = chunk[-1]
        if pts[-1] != self.goal:
            if not self._finite_at(x, y):
                return np.array(pts[:1])
            # Did not converge: finish along the Dijkstra predecessors (always terminates).
            nx, res = self._nx, self._res
            iy, ix = self.grid.cell(*pts[-1])
            c = iy * nx + ix
            guard = 0
            while c >= 0 and guard < nx * self._ny:
                pts.append((self._x0 + (c % nx + 0.5) * res, self._y0 + (c // nx + 0.5) * res))
                c = int(self._predl[c])
                guard += 1
            pts.append(self.goal)
        return np.array(pts)

    # -- length and reachability --------------------------------------------

    def _finite_at(self, x: float, y: float) -> bool:
        iy, ix = self.grid.cell(x, y)
        return bool(self._finite[iy * self._nx + ix])

    def _cell_length(self, c: int) -> float:
        """Length [m] of the Dijkstra path from cell ``c`` to the goal position (memoised)."""
        known, length, predl = self._known, self._length, self._predl
        if known[c]:
            return length[c]
        if not self._finite[c]:
            return math.inf
        nx, res = self._nx, self._res
        chain = []
        while c >= 0 and not known[c]:
            chain.append(c)
            c = predl[c]
        if c >= 0:
            acc = length[c]
        else:
            # chain[-1] is the goal cell
            g = chain[-1]
            acc = math.hypot(
                self._x0 + (g % nx + 0.5) * res - self.goal[0],
                self._y0 + (g // nx + 0.5) * res - self.goal[1],
            )
            known[g] = 1
            length[g] = acc
            chain.pop()
            c = g
        for e in reversed(chain):
            dx = (e % nx) - (c % nx)
            dy = (e // nx) - (c // nx)
            acc += res * math.sqrt(dx * dx + dy * dy)
            known[e] = 1
            length[e] = acc
            c = e
        return acc

    def _chain_length(self, x: float, y: float) -> float:
        """Bilinear interpolation of the cell path lengths at ``(x, y)`` over finite corners [m]."""
        ex, ey = self.goal[0] - x, self.goal[1] - y
        dg = math.hypot(ex, ey)
        if dg <= self._direct:
            return dg
        nx, ny = self._nx, self._ny
        fx = min(max((x - self._x0) * self._inv - 0.5, 0.0), nx - 1.000001)
        fy = min(max((y - self._y0) * self._inv - 0.5, 0.0), ny - 1.000001)
        ix, iy = int(fx), int(fy)
        tx, ty = fx - ix, fy - iy
        a = iy * nx + ix
        acc = 0.0
        wsum = 0.0
        for c, w in (
            (a, (1 - tx) * (1 - ty)),
            (a + 1, tx * (1 - ty)),
            (a + nx, (1 - tx) * ty),
            (a + nx + 1, tx * ty),
        ):
            if w > 0.0 and self._finite[c]:
                acc += w * self._cell_length(c)
                wsum += w
        if wsum <= 0.0:
            iy, ix = self.grid.cell(x, y)
            return self._cell_length(iy * nx + ix)
        return acc / wsum

    def reachable(self, x: float, y: float) -> bool:
        """True when a path from ``(x, y)`` to the goal stays out of the inflated obstacles.

        A position in a free cell must be connected to the goal through free
        cells; one in a lethal cell (closer to an obstacle than the
        inflation) counts as reachable when the free region next to it is.
        Outside the grid: ``False``.
        """
        g = self.grid
        if not g.contains(x, y):
            return False
        nx, ny = self._nx, self._ny
        iy, ix = g.cell(x, y)
        c = iy * nx + ix
        if self._free[c]:
            return bool(self._conn[c])
        fx = min(max((x - self._x0) * self._inv - 0.5, 0.0), nx - 1.000001)
        fy = min(max((y - self._y0) * self._inv - 0.5, 0.0), ny - 1.000001)
        a = int(fy) * nx + int(fx)
        corners = (a, a + 1, a + nx, a + nx + 1)
        if any(self._free[k] for k in corners):
            return any(self._conn[k] for k in corners)
        if self._nearest_free is None:
            from scipy.ndimage import distance_transform_edt

            if not self.free.any():
                return False
            _, ind = distance_transform_edt(~self.free, return_indices=True)
            self._nearest_free = (ind[0] * nx + ind[1]).reshape(-1)
        return bool(self._conn[int(self._nearest_free[c])])

    def remaining_length(self, x: float, y: float) -> float:
        """Length of the planned path from ``(x, y)`` to the goal [m]; ``inf`` when not :meth:`reachable`.

        The length of the Dijkstra path of the surrounding cells (within
        ~3 % of the walked path), interpolated bilinearly; the straight
        distance in the last 2 cells. ~1 us once the cells around are known.
        """
        if not self.reachable(x, y):
            return math.inf
        return self._chain_length(x, y)


def _edge_weights_window(
    cost: np.ndarray, res: float, w: np.ndarray, r0: int, r1: int, c0: int, c1: int
) -> None:
    """Update the move weights ``w`` after the costs of cells ``[r0:r1, c0:c1]`` changed.

    Recomputes (see :func:`harness.grid._edge_weights`) every move that
    starts, passes or ends there and leaves the others. A move spans at
    most 2 cells, so the moves of the cells within 2 of the changed block
    change; their weights need the costs within 2 more.
    """
    ny, nx = cost.shape
    a0, a1 = max(0, r0 - 2), min(ny, r1 + 2)  # cells whose weights change
    b0, b1 = max(0, c0 - 2), min(nx, c1 + 2)
    s0, s1 = max(0, a0 - 2), min(ny, a1 + 2)  # the costs they need
    t0, t1 = max(0, b0 - 2), min(nx, b1 + 2)
    sub = np.empty((s1 - s0, t1 - t0, w.shape[2]))
    # off the sub-array counts as impassable, which is right only at the grid's edge,
    # and the rows and columns kept are at least 2 cells away from any other side
    _edge_weights(cost[s0:s1, t0:t1], res, sub)
    w[a0:a1, b0:b1] = sub[a0 - s0 : a1 - s0, b0 - t0 : b1 - t0]


def make_planner(scenario: Scenario, seed: int = 0) -> Planner:
    """The planner the scenario asks for (``planner.backend``).

    Args:
        scenario: the scenario.
        seed: seed of the OMPL backend (the grid backend is deterministic).

    Raises:
        PlanningError: the OMPL backend found no path.
    """
    backend = scenario.planner.backend
    if backend == "grid":
        return GridPlanner(scenario)
    if backend == "ompl":
        return OmplPlanner(scenario, seed=seed)
    raise ConfigError(
        f"unknown planner backend {backend!r}",
        file=scenario.source,
        path="planner.backend",
        value=backend,
        expected="'grid' or 'ompl'",
    )


from harness.planner_ompl import OmplPlanner  # noqa: E402  (after _GridLookups: it subclasses it)

__all__ = [
    "LETHAL_COST",
    "PLAN_POINTS",
    "PLAN_SPACING",
    "PREVIEW_POINTS",
    "PREVIEW_SPACING",
    "GridPlanner",
    "OccupancyGrid",
    "OmplPlanner",
    "Planner",
    "box_signed_distance",
    "circle_signed_distance",
    "make_planner",
]
