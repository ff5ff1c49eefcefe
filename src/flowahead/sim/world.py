"""Seeded room layouts: walls, furniture, lights and materials, as plain geometry.

A :class:`RoomLayout` is what a seed means; it knows nothing of MuJoCo, so the same layout
drives the physics model (:mod:`flowahead.sim.model`), the driver's start pose and the
top-down map (:mod:`flowahead.sim.topdown`). The room is centred on the world origin, x
along its width, y along its depth, z up; the floor is z = 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flowahead.errors import InvalidParameterError

WALL_THICKNESS = 0.12
# Free space kept around every free-standing piece so the robot can pass between them.
PASSAGE = 0.75
# The robot's footprint radius (plus margin) for choosing poses that start free.
ROBOT_CLEARANCE = 0.45

FURNITURE_KINDS = ("box", "cabinet", "table", "cylinder")
#: Range of table heights (m): the top of their table tops.
TABLE_HEIGHTS = (0.72, 0.78)
# Texture kind used by each kind of piece (one material per kind in a room).
MATERIAL_OF = {
    "wall": "wall",
    "partition": "wall",
    "box": "plastic",
    "cabinet": "wood",
    "table": "wood",
    "cylinder": "metal",
    "seat": "fabric",
}


@dataclass(frozen=True)
class Piece:
    """One static object of the room.

    Attributes
    ----------
    kind : str
        "wall", "partition", or one of :data:`FURNITURE_KINDS` or "seat".
    center : (float, float)
        Footprint centre (x, y) in metres.
    half : (float, float)
        Footprint half extents along the piece's own x and y (radius twice for cylinders).
    height : float
        Height of the top above the floor.
    yaw : float
        Rotation about z in radians.
    """

    kind: str
    center: tuple[float, float]
    half: tuple[float, float]
    height: float
    yaw: float = 0.0

    def corners(self) -> np.ndarray:
        """Footprint corners (4, 2) in world x, y (the bounding square for cylinders)."""
        hx, hy = self.half
        local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        return local @ np.array([[c, s], [-s, c]]) + np.asarray(self.center)

    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned footprint bounds (min xy, max xy)."""
        pts = self.corners()
        return pts.min(axis=0), pts.max(axis=0)


@dataclass(frozen=True)
class Light:
    """A ceiling light: position, direction and diffuse colour."""

    pos: tuple[float, float, float]
    direction: tuple[float, float, float]
    diffuse: tuple[float, float, float]


@dataclass
class RoomLayout:
    """Everything a world seed determines.

    Attributes
    ----------
    seed : int
        The world seed.
    width, depth, wall_height : float
        Interior size of the room in metres.
    pieces : list of Piece
        Walls, partitions and furniture.
    lights : list of Light
        Ceiling lights.
    ambient : float
        Ambient light level of the headlight (0..1).
    walker_path : ndarray
        (2, 2) end points of the moving obstacle's back-and-forth walk.
    """

    seed: int
    width: float
    depth: float
    wall_height: float
    pieces: list[Piece] = field(default_factory=list)
    lights: list[Light] = field(default_factory=list)
    ambient: float = 0.3
    walker_path: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))

    def furniture(self) -> list[Piece]:
        """Pieces other than the outer walls."""
        return [p for p in self.pieces if p.kind != "wall"]

    def clearance(self, xy: np.ndarray) -> np.ndarray:
        """Distance from each point (n, 2) to the nearest piece footprint (0 inside one).

        Footprints are treated as their oriented rectangles (cylinders as circles).
        """
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        best = np.full(len(xy), np.inf)
        for p in self.pieces:
            d = xy - np.asarray(p.center)
            if p.kind == "cylinder":
                dist = np.maximum(np.hypot(d[:, 0], d[:, 1]) - p.half[0], 0.0)
            else:
                c, s = np.cos(p.yaw), np.sin(p.yaw)
                local = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], 1)
                out = np.maximum(np.abs(local) - np.asarray(p.half), 0.0)
                dist = np.hypot(out[:, 0], out[:, 1])
            best = np.minimum(best, dist)
        return best

    def free_pose(self, rng: np.random.Generator, clearance: float = ROBOT_CLEARANCE) -> tuple:
        """A random (x, y, yaw) whose footprint circle of radius ``clearance`` is free."""
        hx, hy = self.width / 2 - clearance, self.depth / 2 - clearance
        for _ in range(10000):
            xy = np.array([rng.uniform(-hx, hx), rng.uniform(-hy, hy)])
            if self.clearance(xy)[0] > clearance:
                return float(xy[0]), float(xy[1]), float(rng.uniform(-np.pi, np.pi))
        raise RuntimeError(f"world {self.seed}: no free pose found")  # pragma: no cover


def _walls(width: float, depth: float, height: float) -> list[Piece]:
    t = WALL_THICKNESS / 2
    hx, hy = width / 2, depth / 2
    return [
        Piece("wall", (0.0, hy + t), (hx + 2 * t, t), height),
        Piece("wall", (0.0, -hy - t), (hx + 2 * t, t), height),
        Piece("wall", (hx + t, 0.0), (t, hy), height),
        Piece("wall", (-hx - t, 0.0), (t, hy), height),
    ]


def _random_piece(rng: np.random.Generator, kind: str, width: float, depth: float) -> Piece:
    """A piece of the given kind with a random size; placed against a wall or free-standing."""
    if kind == "box":
        half = (rng.uniform(0.18, 0.45), rng.uniform(0.18, 0.45))
        height = rng.uniform(0.3, 0.9)
    elif kind == "cabinet":
        half = (rng.uniform(0.3, 0.65), rng.uniform(0.2, 0.3))
        height = rng.uniform(1.2, 2.0)
    elif kind == "table":
        half = (rng.uniform(0.4, 0.8), rng.uniform(0.3, 0.5))
        height = rng.uniform(*TABLE_HEIGHTS)
    elif kind == "seat":
        half = (rng.uniform(0.22, 0.3),) * 2
        height = rng.uniform(0.42, 0.5)
    else:  # cylinder: bins, pillars
        r = rng.uniform(0.12, 0.35)
        half = (r, r)
        height = rng.uniform(0.5, 1.3)
    against_wall = kind == "cabinet" or (kind in ("box", "table") and rng.random() < 0.4)
    if against_wall:
        side = int(rng.integers(4))
        yaw = (0.0, np.pi, np.pi / 2, -np.pi / 2)[side]
        hx, hy = width / 2, depth / 2
        along = rng.uniform(-1, 1)
        if side == 0:  # back against the wall at y = +depth/2
            center = (along * (hx - half[0] - 0.05), hy - half[1] - 0.02)
        elif side == 1:
            center = (along * (hx - half[0] - 0.05), -hy + half[1] + 0.02)
        elif side == 2:
            center = (-hx + half[1] + 0.02, along * (hy - half[0] - 0.05))
        else:
            center = (hx - half[1] - 0.02, along * (hy - half[0] - 0.05))
        # A piece against a wall faces into the room: rotate so its depth meets the wall.
        return Piece(kind, center, half, height, yaw)
    margin = PASSAGE + max(half)
    center = (
        rng.uniform(-width / 2 + margin, width / 2 - margin),
        rng.uniform(-depth / 2 + margin, depth / 2 - margin),
    )
    yaw = rng.choice([0.0, np.pi / 2]) + (rng.normal(0, 0.25) if rng.random() < 0.5 else 0.0)
    return Piece(kind, center, half, height, float(yaw))


def _fits(piece: Piece, placed: list[Piece], width: float, depth: float) -> bool:
    lo, hi = piece.aabb()
    if lo[0] < -width / 2 - 1e-6 or hi[0] > width / 2 + 1e-6:
        return False
    if lo[1] < -depth / 2 - 1e-6 or hi[1] > depth / 2 + 1e-6:
        return False
    for other in placed:
        if other.kind == "wall":
            continue
        olo, ohi = other.aabb()
        if np.all(lo < ohi + PASSAGE) and np.all(olo < hi + PASSAGE):
            return False
    return True


def generate_room(seed: int) -> RoomLayout:
    """The room of a world seed: the same seed gives the same room, bit for bit.

    Parameters
    ----------
    seed : int
        World seed (any non-negative integer).

    Returns
    -------
    RoomLayout
    """
    if int(seed) < 0:
        raise InvalidParameterError(f"world_seed must be non-negative, got {seed}")
    rng = np.random.default_rng([int(seed), 0x5EED])
    width = float(rng.uniform(5.5, 9.0))
    depth = float(rng.uniform(4.5, 7.5))
    height = float(rng.uniform(2.4, 3.0))
    pieces = _walls(width, depth, height)
    placed: list[Piece] = list(pieces)
    if rng.random() < 0.5:
        # A partition wall from one side, leaving a wide gap at its end.
        length = rng.uniform(0.3, 0.45) * depth
        x = rng.uniform(-0.25, 0.25) * width
        sign = rng.choice([-1.0, 1.0])
        center = (x, sign * (depth / 2 - length / 2))
        placed.append(Piece("partition", center, (0.06, length / 2), height))
    n_pieces = int(rng.integers(6, 11))
    kinds = ["cabinet", "table", "box", "cylinder", "seat"]
    for i in range(n_pieces):
        kind = kinds[i] if i < len(kinds) else str(rng.choice(kinds, p=[0.2, 0.2, 0.3, 0.2, 0.1]))
        for _ in range(60):
            piece = _random_piece(rng, kind, width, depth)
            if _fits(piece, placed, width, depth):
                placed.append(piece)
                break
    lights = []
    n_lights = int(rng.integers(1, 3))
    for i in range(n_lights):
        x = (i - (n_lights - 1) / 2) * width / n_lights + rng.uniform(-0.5, 0.5)
        warmth = rng.uniform(-0.08, 0.08)
        level = rng.uniform(0.45, 0.7)
        lights.append(
            Light(
                (float(x), float(rng.uniform(-0.5, 0.5)), height - 0.05),
                (float(rng.normal(0, 0.2)), float(rng.normal(0, 0.2)), -1.0),
                (level + warmth, level, level - warmth),
            )
        )
    layout = RoomLayout(seed, width, depth, height, placed, lights, float(rng.uniform(0.3, 0.45)))
    layout.walker_path = _walker_path(layout, rng)
    return layout


def _walker_path(layout: RoomLayout, rng: np.random.Generator) -> np.ndarray:
    """Two free points at least 2 m apart joined by a free straight line (the walk)."""
    best = None
    for _ in range(300):
        a = np.array(layout.free_pose(rng, clearance=0.5)[:2])
        b = np.array(layout.free_pose(rng, clearance=0.5)[:2])
        line = a + np.linspace(0.0, 1.0, 40)[:, None] * (b - a)
        free = layout.clearance(line).min()
        if free > 0.4 and np.hypot(*(b - a)) > 2.0:
            return np.array([a, b])
        if best is None or free > best[0]:
            best = (free, np.array([a, b]))
    return best[1]
