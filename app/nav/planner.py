"""Grid path planners over a cost map (app/nav/grid.py): A* from scratch, and D* Lite
(Koenig & Likhachev 2002, the optimised version), which repairs its previous search
when cells change cost or the robot moves, instead of starting over.

Both search the same graph: 8-connected cells, an edge's cost its length (1 or sqrt 2
cells) times the mean of its two cells' costs, no edge into a blocked cell, and no
diagonal that cuts the corner of a blocked cell. Costs are per metre, >= 1, so the
octile distance is an admissible heuristic. Cells are (row, col); internally the grid is
padded with one blocked cell all round and indexed flat, which keeps bounds checks out
of the inner loops.

The search runs in integers (costs to 0.01, steps 1000 and 1414): D* Lite's stopping
test compares keys summed along different routes, and in floats two equally long routes
differ in their last bits, which ended searches early with a wrong cost-to-goal.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

INF = math.inf
COST_UNITS = 100  # cost per metre to 0.01
STRAIGHT, DIAGONAL = 1000, 1414  # step lengths, 1/1000 cell
UNIT = 2 * COST_UNITS * STRAIGHT  # an edge is step * (cost_u + cost_v): one free cell


@dataclass(frozen=True)
class Plan:
    """A path of cells from start to goal (both included), its cost (cell units times
    cost per metre: multiply by the resolution for metres) and the work done."""

    cells: tuple[tuple[int, int], ...]
    cost: float
    expanded: int

    @property
    def found(self) -> bool:
        return bool(self.cells)


class _Graph:
    """The padded, flattened cost grid and its 8 neighbour offsets."""

    def __init__(self, cost: np.ndarray) -> None:
        h, w = cost.shape
        self.rows, self.cols, self.W = h, w, w + 2
        self.cost = np.full((h + 2, w + 2), INF)
        self.cost[1:-1, 1:-1] = cost
        self.flat = _units(self.cost)
        W = self.W
        # (offset, step length, the two orthogonal cells a diagonal passes between)
        self.moves = [
            (1, STRAIGHT, 0, 0),
            (-1, STRAIGHT, 0, 0),
            (W, STRAIGHT, 0, 0),
            (-W, STRAIGHT, 0, 0),
            (W + 1, DIAGONAL, W, 1),
            (W - 1, DIAGONAL, W, -1),
            (-W + 1, DIAGONAL, -W, 1),
            (-W - 1, DIAGONAL, -W, -1),
        ]

    def index(self, cell) -> int:
        r, c = int(cell[0]), int(cell[1])
        if not (0 <= r < self.rows and 0 <= c < self.cols):
            raise ValueError(f"cell {cell} is outside the {self.rows}x{self.cols} grid")
        return (r + 1) * self.W + c + 1

    def cell(self, i: int) -> tuple[int, int]:
        return i // self.W - 1, i % self.W - 1

    def edges(self, u: int):
        """(v, cost) of the edges out of u (the graph is undirected: also into u)."""
        f = self.flat
        cu = f[u]
        if cu == INF:
            return
        for off, step, a, b in self.moves:
            v = u + off
            cv = f[v]
            if cv == INF:
                continue
            if a and (f[u + a] == INF or f[u + b] == INF):
                continue
            yield v, step * (cu + cv)

    def neighbours(self, u: int) -> list[int]:
        """All 8 neighbours of a cell inside the padded grid, passable or not."""
        return [u + off for off, _, _, _ in self.moves]

    def h(self, a: int, b: int) -> int:
        """Octile distance at the lowest cost: never more than the true cost."""
        W = self.W
        dr = abs(a // W - b // W)
        dc = abs(a % W - b % W)
        lo, hi = min(dr, dc), max(dr, dc)
        return 2 * COST_UNITS * (DIAGONAL * lo + STRAIGHT * (hi - lo))


def _units(cost: np.ndarray) -> list:
    """Cell costs as integers (0.01 per metre), blocked cells as inf."""
    flat = cost.reshape(-1)
    units = np.round(np.where(np.isfinite(flat), flat, 0.0) * COST_UNITS).astype(np.int64)
    finite = np.isfinite(flat).tolist()
    return [int(u) if f else INF for u, f in zip(units.tolist(), finite, strict=True)]


def astar(cost: np.ndarray, start, goal) -> Plan:
    """A* from scratch over the cost map; an empty Plan when the goal cannot be reached."""
    g = _Graph(cost)
    s, t = g.index(start), g.index(goal)
    if g.flat[s] == INF or g.flat[t] == INF:
        return Plan((), INF, 0)
    best = {s: 0}
    parent = {s: -1}
    heap = [(g.h(s, t), 0, s)]
    closed = set()
    expanded = 0
    while heap:
        _, gu, u = heapq.heappop(heap)
        if u in closed:
            continue
        closed.add(u)
        expanded += 1
        if u == t:
            path = []
            while u != -1:
                path.append(g.cell(u))
                u = parent[u]
            return Plan(tuple(reversed(path)), gu / UNIT, expanded)
        for v, c in g.edges(u):
            nv = gu + c
            if nv < best.get(v, INF):
                best[v] = nv
                parent[v] = u
                heapq.heappush(heap, (nv + g.h(v, t), nv, v))
    return Plan((), INF, expanded)


class DStarLite:
    """Incremental shortest paths from a moving start to a fixed goal.

    Searches backwards from the goal, so g[u] is u's cost-to-goal. After new costs
    (`update_costs`) and a move (`move_to`), `plan()` repairs only what changed.
    """

    def __init__(self, cost: np.ndarray, start, goal) -> None:
        self.g_ = _Graph(cost)
        n = len(self.g_.flat)
        self.g = [INF] * n
        self.rhs = [INF] * n
        self.goal = self.g_.index(goal)
        self.start = self.g_.index(start)
        self.last = self.start
        self.km = 0
        self.queue: list = []
        self.queued: dict[int, tuple[float, float]] = {}
        self.expanded = 0
        self.rhs[self.goal] = 0
        self._push(self.goal)

    # -- the queue, with lazy deletion
    def _key(self, u: int) -> tuple[float, float]:
        m = min(self.g[u], self.rhs[u])
        return (m + self.g_.h(self.start, u) + self.km, m)

    def _push(self, u: int) -> None:
        k = self._key(u)
        self.queued[u] = k
        heapq.heappush(self.queue, (k[0], k[1], u))

    def _top(self):
        q = self.queue
        while q:
            k1, k2, u = q[0]
            if self.queued.get(u) == (k1, k2):
                return (k1, k2), u
            heapq.heappop(q)
        return (INF, INF), -1

    def _update(self, u: int) -> None:
        if u != self.goal:
            best = INF
            g = self.g
            for v, c in self.g_.edges(u):
                if c + g[v] < best:
                    best = c + g[v]
            self.rhs[u] = best
        self.queued.pop(u, None)
        if self.g[u] != self.rhs[u]:
            self._push(u)

    def _compute(self) -> None:
        g, rhs, graph = self.g, self.rhs, self.g_
        while True:
            k_old, u = self._top()
            if u < 0:
                return
            k_start = self._key(self.start)
            # the paper's "rhs > g" stops on a key tie with the start still overconsistent
            # (g = inf): run until the start is consistent
            if not (k_old < k_start or rhs[self.start] != g[self.start]):
                return
            k_new = self._key(u)
            self.expanded += 1
            if k_old < k_new:
                self._push(u)
            elif g[u] > rhs[u]:
                g[u] = rhs[u]
                del self.queued[u]
                heapq.heappop(self.queue)
                for v, c in graph.edges(u):
                    if v != self.goal and c + g[u] < rhs[v]:
                        rhs[v] = c + g[u]
                        self.queued.pop(v, None)
                        if g[v] != rhs[v]:
                            self._push(v)
            else:
                g[u] = INF
                self._update(u)
                for v in graph.neighbours(u):
                    self._update(v)

    # -- the public part
    def update_costs(self, cost: np.ndarray) -> int:
        """Take a new cost map (same shape); returns how many cells changed."""
        graph = self.g_
        new = np.full_like(graph.cost, INF)
        new[1:-1, 1:-1] = cost
        changed = np.flatnonzero(new.reshape(-1) != graph.cost.reshape(-1))
        if len(changed) == 0:
            return 0
        graph.cost = new
        units = _units(new.reshape(-1)[changed])
        for i, u in zip(changed.tolist(), units, strict=True):
            graph.flat[i] = u
        touched = set()
        W = graph.W
        for i in changed.tolist():
            for off in (0, 1, -1, W, -W, W + 1, W - 1, -W + 1, -W - 1):
                touched.add(i + off)
        for u in touched:
            if 0 <= u < len(graph.flat):
                self._update(u)
        return len(changed)

    def move_to(self, start) -> None:
        s = self.g_.index(start)
        if s != self.start:
            self.km += self.g_.h(self.last, s)
            self.last = self.start = s

    def plan(self, max_cells: int = 100000) -> Plan:
        """Repair the search and read the path off it (greedy descent of g)."""
        before = self.expanded
        self._compute()
        graph, g, rhs = self.g_, self.g, self.rhs
        u = self.start
        if g[u] == INF:
            return Plan((), INF, self.expanded - before)
        cells = [graph.cell(u)]
        total = 0
        seen = {u}
        while u != self.goal and len(cells) < max_cells:
            best, nxt, step = INF, -1, 0.0
            for v, c in graph.edges(u):
                # a cell still queued with g below rhs has a stale, too-low g: not a way
                if c + g[v] < best and g[v] >= rhs[v]:
                    best, nxt, step = c + g[v], v, c
            if nxt < 0 or best == INF or nxt in seen:
                return Plan((), INF, self.expanded - before)
            total += step
            u = nxt
            seen.add(u)
            cells.append(graph.cell(u))
        return Plan(tuple(cells), total / UNIT, self.expanded - before)

    @property
    def cost(self) -> np.ndarray:
        return self.g_.cost[1:-1, 1:-1]
