"""Turn a :class:`~flowahead.sim.world.RoomLayout` into a compiled MuJoCo model.

Every static piece is two things: a collision primitive (hidden from the renderer) and a
visual mesh whose faces carry metric texture coordinates (:mod:`flowahead.sim.geometry`).
Textures are generated per room from the world seed (:mod:`flowahead.sim.textures`).
"""

from __future__ import annotations

import mujoco
import numpy as np

from flowahead.sim.geometry import TexturedMesh, box_mesh, cylinder_mesh
from flowahead.sim.robot import COLLISION_GROUP, CameraMount, add_robot
from flowahead.sim.textures import make_texture
from flowahead.sim.world import MATERIAL_OF, Piece, RoomLayout

TEXTURE_SIZE = 512
# Metres covered by one repeat of each material's texture.
TILE_METRES = {
    "floor": 2.0,
    "wall": 1.6,
    "ceiling": 2.0,
    "wood": 0.9,
    "plastic": 0.7,
    "metal": 0.8,
    "fabric": 0.6,
    "person": 0.8,
}
WALKER_HALF = (0.16, 0.24, 0.85)  # a person-sized box: depth along its walk, shoulders, height
TABLE_TOP = 0.03  # table top half thickness
TABLE_LEG = 0.03  # table leg half width


def _quat_yaw(yaw: float) -> list[float]:
    return [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))]


class _Builder:
    """Adds textured visual meshes and hidden collision primitives to one MjSpec."""

    def __init__(self, spec: mujoco.MjSpec, rng: np.random.Generator) -> None:
        self.spec = spec
        self.rng = rng
        self.count = 0

    def material(self, kind: str) -> str:
        name = f"mat_{kind}"
        tex = self.spec.add_texture(
            name=f"tex_{kind}",
            type=mujoco.mjtTexture.mjTEXTURE_2D,
            width=TEXTURE_SIZE,
            height=TEXTURE_SIZE,
            nchannel=3,
        )
        tex.data = make_texture(self.rng, kind, TEXTURE_SIZE).tobytes()
        mat = self.spec.add_material(name=name)
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
        mat.specular = 0.1
        mat.shininess = 0.2
        mat.reflectance = 0.0
        return name

    def visual(self, body, mesh: TexturedMesh, pos, yaw: float, material: str) -> None:
        self.count += 1
        name = f"vis_{self.count}"
        m = self.spec.add_mesh(name=name)
        m.uservert = mesh.vertices.ravel().tolist()
        m.userface = mesh.faces.ravel().tolist()
        m.usertexcoord = mesh.texcoords.ravel().tolist()
        m.userfacetexcoord = mesh.faces.ravel().tolist()
        geom = body.add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=name,
            pos=list(pos),
            quat=_quat_yaw(yaw),
            material=material,
        )
        geom.contype = geom.conaffinity = 0
        geom.group = 0

    def collider(self, body, gtype, pos, size, yaw: float, name: str | None = None) -> None:
        self.count += 1
        geom = body.add_geom(
            name=name or f"col_{self.count}",
            type=gtype,
            pos=list(pos),
            quat=_quat_yaw(yaw),
            size=list(size),
            group=COLLISION_GROUP,
            rgba=[1.0, 0.0, 0.0, 0.3],
        )
        geom.contype = geom.conaffinity = 1

    def textured_box(self, body, center, half, yaw, material, tile, collide=True) -> None:
        offset = tuple(self.rng.uniform(0.0, 1.0, 2))
        self.visual(body, box_mesh(half, tile, offset), center, yaw, material)
        if collide:
            self.collider(body, mujoco.mjtGeom.mjGEOM_BOX, center, half, yaw)


def _add_piece(b: _Builder, piece: Piece, materials: dict[str, str]) -> None:
    kind_mat = MATERIAL_OF[piece.kind]
    mat, tile = materials[kind_mat], TILE_METRES[kind_mat]
    x, y = piece.center
    hx, hy = piece.half
    world = b.spec.worldbody
    if piece.kind == "cylinder":
        hz = piece.height / 2
        offset = tuple(b.rng.uniform(0.0, 1.0, 2))
        b.visual(world, cylinder_mesh(hx, hz, tile, offset=offset), (x, y, hz), 0.0, mat)
        b.collider(world, mujoco.mjtGeom.mjGEOM_CYLINDER, (x, y, hz), (hx, hz, 0.0), 0.0)
    elif piece.kind == "table":
        top_z = piece.height - TABLE_TOP
        b.textured_box(world, (x, y, top_z), (hx, hy, TABLE_TOP), piece.yaw, mat, tile)
        leg_hz = (piece.height - 2 * TABLE_TOP) / 2
        c, s = np.cos(piece.yaw), np.sin(piece.yaw)
        for sx in (-1, 1):
            for sy in (-1, 1):
                lx, ly = sx * (hx - 2 * TABLE_LEG), sy * (hy - 2 * TABLE_LEG)
                centre = (x + c * lx - s * ly, y + s * lx + c * ly, leg_hz)
                b.textured_box(world, centre, (TABLE_LEG, TABLE_LEG, leg_hz), piece.yaw, mat, tile)
    else:
        hz = piece.height / 2
        b.textured_box(world, (x, y, hz), (hx, hy, hz), piece.yaw, mat, tile)


def build_spec(
    layout: RoomLayout,
    *,
    mount: CameraMount,
    width: int,
    height: int,
    timestep: float,
    walker: bool,
    shadows: bool,
) -> mujoco.MjSpec:
    """The MjSpec of a room with the robot and, optionally, the walking obstacle."""
    rng = np.random.default_rng([layout.seed, 0x7E87])
    spec = mujoco.MjSpec()
    spec.modelname = f"flowahead_room_{layout.seed}"
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.visual.global_.offwidth = max(width, 64)
    spec.visual.global_.offheight = max(height, 64)
    spec.visual.quality.shadowsize = 1024 if shadows else 0
    spec.visual.quality.offsamples = 0
    extent = float(np.hypot(layout.width, layout.depth))
    spec.stat.extent = extent
    spec.visual.map.znear = 0.03 / extent
    spec.visual.map.zfar = 4.0
    spec.visual.headlight.ambient = [layout.ambient] * 3
    spec.visual.headlight.diffuse = [0.25] * 3
    spec.visual.headlight.specular = [0.0] * 3
    b = _Builder(spec, rng)
    kinds = ("floor", "wall", "ceiling", "wood", "plastic", "metal", "fabric", "person")
    materials = {k: b.material(k) for k in kinds}
    world = spec.worldbody
    hx, hy = layout.width / 2 + 0.5, layout.depth / 2 + 0.5
    b.textured_box(
        world,
        (0, 0, -0.05),
        (hx, hy, 0.05),
        0.0,
        materials["floor"],
        TILE_METRES["floor"],
        collide=False,
    )
    b.textured_box(
        world,
        (0, 0, layout.wall_height + 0.05),
        (hx, hy, 0.05),
        0.0,
        materials["ceiling"],
        TILE_METRES["ceiling"],
        collide=False,
    )
    for piece in layout.pieces:
        _add_piece(b, piece, materials)
    for i, light in enumerate(layout.lights):
        world.add_light(
            name=f"light_{i}",
            pos=list(light.pos),
            dir=list(light.direction),
            diffuse=list(light.diffuse),
            specular=[0.1, 0.1, 0.1],
            castshadow=shadows,
            cutoff=80.0,
            exponent=2.0,
        )
    if walker:
        body = world.add_body(name="walker", mocap=True, pos=[*layout.walker_path[0], 0.0])
        b.textured_box(
            body,
            (0, 0, WALKER_HALF[2]),
            WALKER_HALF,
            0.0,
            materials["person"],
            TILE_METRES["person"],
        )
    add_robot(spec, mount)
    return spec


def build_model(layout: RoomLayout, **kwargs) -> mujoco.MjModel:
    """Compile :func:`build_spec`'s spec (same keyword arguments)."""
    return build_spec(layout, **kwargs).compile()
