"""Random levels: valid, with no overlapping spawns and reachable targets, deterministic per seed.

:func:`random_level` is the one entry point (tests, ``tools/bench.py``, sweeps and
``pfarena level random`` call it)::

    level = random_level(n_robots=1000, n_obstacles=200, seed=7)

**Reachable**, concretely. The world is rasterised into square cells of side ``h`` (world units,
about half the robot radius). A cell is *blocked* if its centre lies within
``R_obstacle + r_robot + h`` of an obstacle centre or within ``r_robot + h`` of a wall, where
``r_robot`` is the largest robot radius: the obstacles are inflated by the robot's size, plus one
cell as a margin for positions inside a cell. The free cells are split into 4-connected
components (:func:`free_components`, a flood fill); every robot spawn and every home, goal and
charger is placed on a free cell of the *largest* component, so a disc robot can travel between
any two of them without touching an obstacle or a wall (4-connectivity never cuts corners).
:func:`reachable_ids` recomputes this from a finished level and the tests check it with an
independent breadth-first search.

**No overlap.** Spawns and places are drawn from a jittered lattice of pitch
``P = 2 r_robot + gap``; each lattice point moves by at most ``(P - 2 r_robot) / 2`` per axis, so any
two chosen points are at least ``2 r_robot`` apart. **Places apart**: homes, goals and chargers are
also kept :func:`place_spacing` apart (:data:`PLACE_SPACING_SHARE` of the side of the square each
would have to itself, at least 3 units), so no goal sits next to a home or a charger and the crowds
at two places do not merge into one. **Room around places**: a place is also
kept :data:`PLACE_CLEARANCE` from every obstacle's surface and every wall where the level has room
(:func:`place_candidates`), because a place is where some twenty robots meet, arriving and leaving
at once: one wedged between an obstacle and a wall, or tucked against an obstacle, can be reached
from one side only, and the crowd in front of it takes in a robot every few hundred steps instead
of every few. **Wide ways to places**: where the level has room, places also lie in the largest
free component of a map whose obstacles are inflated by a further :data:`GAP_MARGIN` / 2
(:func:`wide_component`), so none sits in a room reached only through gaps narrower than a robot
diameter plus :data:`GAP_MARGIN`; robots sent to a charger there stalled in the gaps again and
again and ran flat on the way. Obstacles keep a clearance of ``2 r_robot + 0.2``
between each other (found with a uniform-grid hash) so that corridors exist.

Cost: numpy over cells and lattice points; one Python iteration per obstacle (with O(1)
neighbour lookups). 1,000 robots and 200 obstacles take well under a second.
"""

from __future__ import annotations

import math

import numpy as np

from .level import FORMAT, VERSION, Level, parse_level

ROBOT_RADIUS = 0.2
OBSTACLE_RADIUS = (0.6, 1.4)
BATTERY = (50.0, 100.0)
#: The least spacing between two places of a random level (world units), however crowded.
PLACE_SPACING_MIN = 3.0
#: Places are kept this share of the side of the square each would have to itself apart. At 0.5,
#: 200-robot levels with 40 obstacles could put a home, a goal and a charger within 3.7-5.1 units of
#: each other in one plaza ringed by obstacles, whose through-traffic kept a home's robots out for
#: the whole run (2 % stuck on seeds 10-14; 300 robots x 60 obstacles, seeds 0-3: 2.25 %).
PLACE_SPACING_SHARE = 0.7
#: Clearance (world units) kept between a place and any obstacle surface or wall, where there is room
#: (:func:`place_candidates`).
PLACE_CLEARANCE = 1.5
#: Width (world units) beyond a robot's diameter that the gaps on a place's way to the open part of
#: the world must have, where the level has room (:func:`wide_component`).
GAP_MARGIN = 0.5
#: Most grid cells the reachability map may use (the cell side grows to respect it).
MAX_CELLS = 4_000_000


class GenerateError(ValueError):
    """The asked-for level cannot be built (too crowded for its size). One line."""


def default_size(n_robots: int, n_obstacles: int) -> float:
    """Side (world units) of a square world for this many robots and obstacles: at least the
    paper's 20, else about 4 units^2 per robot and 16 per obstacle (comfortable densities)."""
    return float(max(20, math.ceil(math.sqrt(4.0 * n_robots + 16.0 * n_obstacles))))


def default_places(n_robots: int) -> int:
    """Homes, goals and chargers of each kind: one per 20 robots, at least one."""
    return max(1, math.ceil(n_robots / 20))


def _grid(width: float, height: float, robot_r: float) -> tuple[float, int, int]:
    h = min(0.5 * robot_r, 0.25)
    h = max(h, math.sqrt(width * height / MAX_CELLS))
    return h, max(1, int(math.ceil(width / h))), max(1, int(math.ceil(height / h)))


def occupancy(width: float, height: float, obstacles: np.ndarray, robot_r: float,
              cell: float | None = None, shaped=()) -> tuple[np.ndarray, float]:
    """Blocked-cell map ``(ny, nx)`` bool (row ``j`` = y, column ``i`` = x; cell centres at
    ``((i + 0.5) h, (j + 0.5) h)``) and the cell side ``h``. ``obstacles`` is ``(M, 3)``:
    x, y, radius of the circles; ``shaped``: polygon and segment obstacles
    (:class:`pfarena.level.Obstacle`), blocked by their clearance. See the module docstring for
    the inflation rule."""
    h, nx, ny = _grid(width, height, robot_r)
    if cell is not None:
        h = float(cell)
        nx, ny = max(1, int(math.ceil(width / h))), max(1, int(math.ceil(height / h)))
    xs = (np.arange(nx) + 0.5) * h
    ys = (np.arange(ny) + 0.5) * h
    margin = robot_r + h
    blocked = np.zeros((ny, nx), dtype=bool)
    blocked[:, (xs < margin) | (xs > width - margin)] = True
    blocked[(ys < margin) | (ys > height - margin), :] = True
    for x, y, r in np.asarray(obstacles, dtype=np.float64).reshape(-1, 3):
        rr = r + margin
        i0, i1 = max(0, int((x - rr) / h) - 1), min(nx, int((x + rr) / h) + 2)
        j0, j1 = max(0, int((y - rr) / h) - 1), min(ny, int((y + rr) / h) + 2)
        if i0 >= i1 or j0 >= j1:
            continue
        dx = xs[i0:i1] - x
        dy = ys[j0:j1, None] - y
        blocked[j0:j1, i0:i1] |= dx * dx + dy * dy <= rr * rr
    if len(shaped):
        from . import shapes

        for o in shaped:
            rr = o.radius + margin
            i0, i1 = max(0, int((o.x - rr) / h) - 1), min(nx, int((o.x + rr) / h) + 2)
            j0, j1 = max(0, int((o.y - rr) / h) - 1), min(ny, int((o.y + rr) / h) + 2)
            if i0 >= i1 or j0 >= j1:
                continue
            gx, gy = np.meshgrid(xs[i0:i1], ys[j0:j1])
            clear, _ = shapes.clearance(o, np.column_stack([gx.ravel(), gy.ravel()]), margin)
            blocked[j0:j1, i0:i1] |= (clear <= 0).reshape(gx.shape)
    return blocked, h


def free_components(blocked: np.ndarray) -> tuple[np.ndarray, int]:
    """Label the 4-connected components of the free cells: ``(labels (ny, nx) int32, count)``;
    label 0 is blocked, 1..count the components (scipy's connected-component flood fill)."""
    from scipy import ndimage

    labels, count = ndimage.label(~blocked)
    return labels, int(count)


def largest_component(blocked: np.ndarray) -> np.ndarray:
    """Bool map of the largest free 4-connected component (all False if nothing is free)."""
    labels, count = free_components(blocked)
    if count == 0:
        return np.zeros_like(blocked)
    sizes = np.bincount(labels.ravel(), minlength=count + 1)
    sizes[0] = 0
    return labels == int(np.argmax(sizes))


def wide_component(width: float, height: float, obstacles: np.ndarray, robot_r: float, h: float,
                   margin: float = GAP_MARGIN) -> np.ndarray:
    """Bool map ``(ny, nx)`` (cell side ``h``): the largest free component when every gap must let
    through a robot of diameter ``2 robot_r + margin`` (obstacles and walls inflated by
    ``robot_r + margin / 2``). Its cells are the open part of the world that a crowd can reach
    without squeezing through a gap narrower than that; a corner room behind such gaps is not in it."""
    blocked, _ = occupancy(width, height, obstacles, robot_r + 0.5 * margin, cell=h)
    return largest_component(blocked)


def _cells_of(points: np.ndarray, h: float, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    i = np.clip((points[:, 0] / h).astype(np.intp), 0, shape[1] - 1)
    j = np.clip((points[:, 1] / h).astype(np.intp), 0, shape[0] - 1)
    return j, i


def reachable_ids(level: Level) -> dict[str, bool]:
    """For every robot, home, goal and charger: is it on the largest free component of the
    level's occupancy map (obstacles inflated by the largest robot radius)? ``{id: bool}``."""
    robot_r = max(r.radius for r in level.robots)
    obs = np.array([[o.x, o.y, o.radius] for o in level.obstacles if o.shape == "circle"]).reshape(-1, 3)
    blocked, h = occupancy(level.width, level.height, obs, robot_r,
                           shaped=[o for o in level.obstacles if o.shape != "circle"])
    comp = largest_component(blocked)
    things = [*level.robots, *level.homes, *level.goals, *level.chargers]
    pts = np.array([[t.x, t.y] for t in things])
    j, i = _cells_of(pts, h, comp.shape)
    return {t.id: bool(ok) for t, ok in zip(things, comp[j, i])}


def _place_obstacles(rng: np.random.Generator, n: int, width: float, height: float, robot_r: float) -> np.ndarray:
    """``(M, 3)`` non-crowding obstacles (x, y, radius), fully inside the world."""
    if n == 0:
        return np.empty((0, 3))
    lo, hi = OBSTACLE_RADIUS
    hi = min(hi, 0.2 * min(width, height))
    lo = min(lo, hi)
    clear = 2.0 * robot_r + 0.2
    cell = 2.0 * hi + clear
    grid: dict[tuple[int, int], list[int]] = {}
    out: list[tuple[float, float, float]] = []
    tries = 0
    max_tries = 60 * n + 1000
    while len(out) < n and tries < max_tries:
        k = min(max(2 * (n - len(out)), 64), 100_000)
        r = rng.uniform(lo, hi, k)
        x = rng.uniform(r, width - r)
        y = rng.uniform(r, height - r)
        for xi, yi, ri in zip(x.tolist(), y.tolist(), r.tolist()):
            tries += 1
            cx, cy = int(xi // cell), int(yi // cell)
            ok = True
            for gx in (cx - 1, cx, cx + 1):
                for gy in (cy - 1, cy, cy + 1):
                    for m in grid.get((gx, gy), ()):
                        ox, oy, orad = out[m]
                        if (xi - ox) ** 2 + (yi - oy) ** 2 < (ri + orad + clear) ** 2:
                            ok = False
                            break
                    if not ok:
                        break
                if not ok:
                    break
            if ok:
                grid.setdefault((cx, cy), []).append(len(out))
                out.append((round(xi, 3), round(yi, 3), round(ri, 3)))
                if len(out) == n:
                    break
    if len(out) < n:
        raise GenerateError(f"could fit only {len(out)} of {n} obstacles in a {width:g} x {height:g} world; "
                            "use a larger --size or fewer obstacles")
    return np.array(out)


def place_spacing(width: float, height: float, n_places: int) -> float:
    """Least distance :func:`random_level` keeps between two places (homes, goals, chargers):
    :data:`PLACE_SPACING_SHARE` of the side of the square each place would have to itself, at
    least :data:`PLACE_SPACING_MIN` (the spacing shrinks where that many places do not fit).
    A goal next to a home (or a charger) makes trips of a step or two and a crowd that every other
    robot on its way there has to get through."""
    return max(PLACE_SPACING_MIN, PLACE_SPACING_SHARE * math.sqrt(width * height / max(1, n_places)))


def place_candidates(points: np.ndarray, width: float, height: float, obstacles: np.ndarray, robot_r: float,
                     need: int, clearance: float = PLACE_CLEARANCE) -> np.ndarray:
    """Bool ``(K,)``: which of ``points`` ``(K, 2)`` (free spots of the largest component) may hold a
    place: those at least ``clearance`` from every obstacle's surface (``obstacles`` ``(M, 3)``) and
    every wall. Where fewer than ``need`` points qualify the clearance shrinks (x 0.8), down to
    the robot's own, so a crowded level still gets its places. Numpy over points and obstacles."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    obs = np.asarray(obstacles, dtype=np.float64).reshape(-1, 3)
    wall = np.minimum(np.minimum(p[:, 0], width - p[:, 0]), np.minimum(p[:, 1], height - p[:, 1]))
    room = wall
    c = float(clearance)
    if len(obs) and len(p):
        # Only an obstacle whose centre is within clearance + its radius can bring a point's room
        # below the clearance (the most asked for; it only shrinks), so the pairs within that reach
        # (KD-trees) decide every comparison below: memory and time grow with those pairs, not with
        # points x obstacles
        from scipy.spatial import cKDTree

        reach = c + float(obs[:, 2].max()) + 1e-6
        pairs = cKDTree(obs[:, :2]).sparse_distance_matrix(cKDTree(p), reach, output_type="ndarray")
        i, j = pairs["i"], pairs["j"]
        d = np.hypot(p[j, 0] - obs[i, 0], p[j, 1] - obs[i, 1]) - obs[i, 2]
        near = np.full(len(p), np.inf)
        np.minimum.at(near, j, d)
        room = np.minimum(room, near)
    while True:
        ok = room >= c
        if np.count_nonzero(ok) >= need or c <= robot_r:
            return ok if np.count_nonzero(ok) >= need else np.ones(len(p), dtype=bool)
        c = max(robot_r, 0.8 * c)


def _spread(points: np.ndarray, k: int, spacing: float) -> np.ndarray:
    """Indices of ``k`` of ``points`` (already in random order), taken greedily in that order, each
    at least ``spacing`` from the ones taken before; the spacing shrinks (x 0.8) while ``k`` do not
    fit. Numpy over the points, one pass per place."""
    while True:
        taken: list[int] = []
        free = np.ones(len(points), dtype=bool)
        for _ in range(k):
            idx = np.flatnonzero(free)
            if not len(idx):
                break
            c = int(idx[0])
            taken.append(c)
            d = points - points[c]
            free &= (d * d).sum(1) >= spacing * spacing
        if len(taken) == k or spacing < 1e-6:
            return np.array(taken, dtype=np.intp)
        spacing *= 0.8


def _lattice(rng: np.random.Generator, width: float, height: float, robot_r: float) -> np.ndarray:
    """Jittered lattice points ``(K, 2)``, pairwise at least ``2 robot_r`` apart (module docstring)."""
    pitch = 2.0 * robot_r + max(0.3, 1.5 * robot_r)
    jit = 0.5 * (pitch - 2.0 * robot_r) * 0.95
    nx, ny = int(width // pitch), int(height // pitch)
    gx, gy = np.meshgrid((np.arange(nx) + 0.5) * pitch, (np.arange(ny) + 0.5) * pitch)
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    pts += rng.uniform(-jit, jit, pts.shape)
    return np.round(pts, 3)


def random_level(n_robots: int, n_obstacles: int, seed: int, size: float | tuple[float, float] | None = None,
                 *, n_homes: int | None = None, n_goals: int | None = None, n_chargers: int | None = None,
                 robot_radius: float = ROBOT_RADIUS, name: str | None = None) -> Level:
    """A valid random level (see the module docstring for what is guaranteed).

    ``size``: a side (square world) or ``(width, height)`` in world units; ``None`` picks
    :func:`default_size`. Homes, goals and chargers default to :func:`default_places` each.
    Robots get batteries uniform in [50, 100] percent and a random goal and home. The field uses
    ``robot_sigma_factor = 1`` as levels/paper.json does, and the controller ``keep_right = 0`` (a
    crowd's turned repulsion swirls among many obstacles); every other parameter keeps its default.
    The same arguments always give the same level. Raises GenerateError if it does not fit.
    """
    for label, v in (("n_robots", n_robots), ("n_obstacles", n_obstacles)):
        if isinstance(v, bool) or int(v) != v or v < 0:
            raise GenerateError(f"{label} must be a whole number >= 0, got {v!r}")
    n_robots, n_obstacles = int(n_robots), int(n_obstacles)
    if n_robots < 1:
        raise GenerateError("a level needs at least one robot")
    if not (robot_radius > 0):
        raise GenerateError(f"robot radius must be > 0, got {robot_radius!r}")
    if size is None:
        width = height = default_size(n_robots, n_obstacles)
    elif isinstance(size, (int, float)):
        width = height = float(size)
    else:
        width, height = (float(s) for s in size)
    if not (width > 0 and height > 0 and math.isfinite(width) and math.isfinite(height)):
        raise GenerateError(f"world size must be positive, got {width:g} x {height:g}")
    n_h = default_places(n_robots) if n_homes is None else int(n_homes)
    n_g = default_places(n_robots) if n_goals is None else int(n_goals)
    n_c = default_places(n_robots) if n_chargers is None else int(n_chargers)
    if n_h < 1 or n_g < 1 or n_c < 0:
        raise GenerateError("a level needs at least one home and one goal")

    rng = np.random.default_rng(seed)
    obstacles = _place_obstacles(rng, n_obstacles, width, height, robot_radius)
    blocked, h = occupancy(width, height, obstacles, robot_radius)
    comp = largest_component(blocked)
    pts = _lattice(rng, width, height, robot_radius)
    if len(pts):
        j, i = _cells_of(pts, h, comp.shape)
        pts = pts[comp[j, i]]
    need = n_robots + n_h + n_g + n_c
    if len(pts) < need:
        raise GenerateError(f"only {len(pts)} free spots for {n_robots} robots and {n_h + n_g + n_c} places in a "
                            f"{width:g} x {height:g} world with {n_obstacles} obstacles; use a larger --size")
    order = pts[rng.permutation(len(pts))]
    n_places = n_h + n_g + n_c
    ok = place_candidates(order, width, height, obstacles, robot_radius, n_places)
    wide = wide_component(width, height, obstacles, robot_radius, h)
    j, i = _cells_of(order, h, wide.shape)
    if np.count_nonzero(ok & wide[j, i]) >= n_places:  # else too crowded to be choosy
        ok &= wide[j, i]
    roomy = np.flatnonzero(ok)
    pick = roomy[_spread(order[roomy], n_places, place_spacing(width, height, n_places))]
    places = order[pick]
    rest = np.ones(len(order), dtype=bool)
    rest[pick] = False
    spawns = order[rest][:n_robots]
    batteries = np.round(rng.uniform(*BATTERY, n_robots), 1)
    goal_of = rng.integers(0, n_g, n_robots)
    home_of = rng.integers(0, n_h, n_robots)

    def place_list(prefix: str, block: np.ndarray) -> list[dict]:
        return [{"id": f"{prefix}{k + 1}", "x": float(x), "y": float(y)} for k, (x, y) in enumerate(block.tolist())]

    data = {
        "format": FORMAT, "version": VERSION,
        "name": name or f"random-r{n_robots}-o{n_obstacles}-s{seed}",
        "description": f"Random level: {n_robots} robots, {n_obstacles} obstacles, seed {seed} "
                       "(pfarena.generate.random_level).",
        "world": {"width": width, "height": height},
        "obstacles": [{"id": f"o{k + 1}", "x": float(x), "y": float(y), "radius": float(r)}
                      for k, (x, y, r) in enumerate(obstacles.tolist())],
        "robots": [{"id": f"r{k + 1}", "x": float(x), "y": float(y), "radius": float(robot_radius),
                    "battery": float(b), "goal": f"g{int(g) + 1}", "home": f"h{int(hh) + 1}"}
                   for k, ((x, y), b, g, hh) in enumerate(zip(spawns.tolist(), batteries.tolist(),
                                                              goal_of.tolist(), home_of.tolist()))],
        "homes": place_list("h", places[:n_h]),
        "goals": place_list("g", places[n_h:n_h + n_g]),
        "chargers": place_list("c", places[n_h + n_g:]),
        # The robot repulsion of levels/paper.json: with the paper's 1/16 the robots' Gaussians
        # reach less than one step of closing motion, and crowds collide (docs/paper-notes.md).
        "field": {"robot_sigma_factor": 1.0},
        # Straight robot repulsion (no keep-right): among many obstacles the turned repulsion of a
        # crowd adds up to a swirl that holds robots in the pocket in front of a gap for thousands
        # of steps (docs/energy.md, the navigation suite).
        "controller": {"keep_right": 0.0},
    }
    return parse_level(data)
