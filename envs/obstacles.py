"""Obstacles (box, sphere, cylinder, mesh), spawned only where they clear the arm.

An obstacle spawned overlapping the arm gives huge penetration forces on the first step, so
``spawn`` first measures the distance between the obstacle and every collision surface of the
arm with python-fcl and raises ``ValueError`` if they overlap or are closer than
``min_clearance``. By default the arm's surfaces are the convex hulls of its collision meshes,
because that is what PyBullet collides a moving body with; ``surface="mesh"`` uses the meshes.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import fcl
import numpy as np
import pybullet as p
import trimesh
import yourdfpy

from touchloc.envs.arm import Arm
from touchloc.envs.sim import Simulator

DEFAULT_CLEARANCE = 2e-3  # m; PyBullet reports contacts ~1 mm outside a hull already


@dataclass(frozen=True)
class Box:
    half_extents: tuple[float, float, float]  # m


@dataclass(frozen=True)
class Sphere:
    radius: float  # m


@dataclass(frozen=True)
class Cylinder:
    radius: float  # m
    length: float  # m, along the shape's z axis


@dataclass(frozen=True)
class Mesh:
    path: str | Path
    scale: float = 1.0


Shape = Box | Sphere | Cylinder | Mesh


@dataclass
class Obstacle:
    """A spawned obstacle: PyBullet ``id``, pose ``p_WO`` (3,) m, ``R_WO`` (3, 3)."""

    name: str
    id: int
    shape: Shape
    p_WO: np.ndarray
    R_WO: np.ndarray
    mass: float


@dataclass(frozen=True)
class Clearance:
    """Closest approach between an obstacle and an arm.

    ``distance``: m, positive when apart, 0 when touching or overlapping; ``penetration``: m,
    depth when overlapping (0 otherwise; the largest fcl reports, 0 when one body contains
    the other); ``overlapping``: bool; ``link``: the arm's closest link;
    ``p_WA``, ``p_WO``: (3,) m, closest points on the arm and on the obstacle, in world.
    """

    distance: float
    penetration: float
    overlapping: bool
    link: str
    p_WA: np.ndarray
    p_WO: np.ndarray


# -- geometry ---------------------------------------------------------------------------------
def shape_mesh(shape: Shape) -> trimesh.Trimesh:
    """Triangle mesh of ``shape`` in its own frame (m)."""
    if isinstance(shape, Box):
        return trimesh.creation.box(extents=2.0 * np.asarray(shape.half_extents, float))
    if isinstance(shape, Sphere):
        return trimesh.creation.icosphere(subdivisions=3, radius=shape.radius)
    if isinstance(shape, Cylinder):
        return trimesh.creation.cylinder(radius=shape.radius, height=shape.length, sections=48)
    if isinstance(shape, Mesh):
        path = Path(shape.path)
        if not path.is_file():
            raise FileNotFoundError(f"mesh file not found: {str(shape.path)!r}")
        m = trimesh.load(path, force="mesh")
        m.apply_scale(shape.scale)
        return m
    raise TypeError(f"not a shape: {shape!r}")


def fcl_geometry(shape: Shape, mesh: trimesh.Trimesh | None = None) -> fcl.CollisionGeometry:
    """python-fcl geometry of ``shape``: exact primitives where fcl has them, else a BVH of
    its triangles (``mesh``, default ``shape_mesh(shape)``)."""
    if isinstance(shape, Box):
        return fcl.Box(*(2.0 * np.asarray(shape.half_extents, float)))
    if isinstance(shape, Sphere):
        return fcl.Sphere(shape.radius)
    if isinstance(shape, Cylinder):
        return fcl.Cylinder(shape.radius, shape.length)
    return _bvh(shape_mesh(shape) if mesh is None else mesh)


def _bvh(mesh: trimesh.Trimesh) -> fcl.BVHModel:
    m = fcl.BVHModel()
    m.beginModel(len(mesh.vertices), len(mesh.faces))
    m.addSubModel(np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int32))
    m.endModel()
    return m


def _resolve_mesh_file(filename: str, urdf: Path) -> Path:
    name = filename.removeprefix("package://").removeprefix("file://")
    cand = Path(name)
    if cand.is_absolute() and cand.is_file():
        return cand
    # Relative to the URDF's folder or any parent (package:// roots vary between URDFs).
    parts = Path(name).parts
    for root in [urdf.parent, *urdf.parent.parents]:
        for k in range(len(parts)):
            c = root.joinpath(*parts[k:])
            if c.is_file():
                return c
    raise FileNotFoundError(f"mesh {filename!r} referenced by {urdf} not found")


def link_surfaces(
    urdf: Path, link_names: list[str], hull: bool = True
) -> dict[str, trimesh.Trimesh]:
    """Collision surface of each link, in its URDF link frame (m): the link's collision
    geometries merged, as their convex hulls when ``hull`` (what PyBullet collides)."""
    robot = yourdfpy.URDF.load(
        str(urdf), build_scene_graph=False, load_meshes=False, load_collision_meshes=False
    )
    out: dict[str, trimesh.Trimesh] = {}
    for lname in link_names:
        link = robot.link_map.get(lname)
        if link is None:
            continue
        parts = []
        for col in link.collisions:
            g = col.geometry
            if g.mesh is not None:
                m = trimesh.load(_resolve_mesh_file(g.mesh.filename, urdf), force="mesh")
                if g.mesh.scale is not None:
                    m.apply_scale(np.broadcast_to(np.asarray(g.mesh.scale, float), 3))
            elif g.box is not None:
                m = trimesh.creation.box(extents=g.box.size)
            elif g.cylinder is not None:
                m = trimesh.creation.cylinder(radius=g.cylinder.radius, height=g.cylinder.length)
            elif g.sphere is not None:
                m = trimesh.creation.icosphere(subdivisions=3, radius=g.sphere.radius)
            else:
                continue
            if hull:
                m = m.convex_hull  # per geometry, as PyBullet builds one hull per shape
            if col.origin is not None:
                m.apply_transform(col.origin)
            parts.append(m)
        if parts:
            out[lname] = trimesh.util.concatenate(parts) if len(parts) > 1 else parts[0]
    return out


def _arm_surfaces(arm: Arm, surface: str) -> dict[int, tuple[trimesh.Trimesh, fcl.BVHModel]]:
    if surface not in ("hull", "mesh"):
        raise ValueError(f"surface must be 'hull' or 'mesh', got {surface!r}")
    cache = arm.__dict__.setdefault("_fcl_surfaces", {})
    if surface not in cache:
        names = [arm.base_name, *arm.link_names]
        meshes = link_surfaces(arm.urdf, names, hull=surface == "hull")
        cache[surface] = {
            arm.link_index(n): (m, _bvh(m)) for n, m in meshes.items() if len(m.faces)
        }
    return cache[surface]


def _link_poses(arm: Arm) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    p_WL, R_WL = arm.link_frames()
    poses = {i: (p_WL[i], R_WL[i]) for i in range(len(arm.link_names))}
    poses[-1] = arm.base_frame()
    return poses


def clearance(
    arm: Arm,
    shape: Shape,
    p_WO: np.ndarray,
    R_WO: np.ndarray | None = None,
    surface: str = "hull",
) -> Clearance:
    """Distance between ``shape`` at pose (``p_WO``, ``R_WO``) and ``arm`` as it is now."""
    R_WO = np.eye(3) if R_WO is None else np.asarray(R_WO, float)
    p_WO = np.asarray(p_WO, float)
    obs_mesh = shape_mesh(shape)
    obs = fcl.CollisionObject(fcl_geometry(shape, obs_mesh), fcl.Transform(R_WO, p_WO))
    obs_W = obs_mesh.copy()
    obs_W.apply_transform(_pose(p_WO, R_WO))
    best: Clearance | None = None
    poses = _link_poses(arm)
    for li, (mesh_L, bvh) in _arm_surfaces(arm, surface).items():
        p_WL, R_WL = poses[li]
        link = fcl.CollisionObject(bvh, fcl.Transform(R_WL, p_WL))
        creq = fcl.CollisionRequest(enable_contact=True, num_max_contacts=64)
        cres = fcl.CollisionResult()
        if fcl.collide(link, obs, creq, cres):
            depth = max((abs(c.penetration_depth) for c in cres.contacts), default=0.0)
            pos = cres.contacts[0].pos if cres.contacts else p_WO
            cand = Clearance(
                0.0, float(depth), True, arm.link_name(li), np.array(pos), np.array(pos)
            )
        else:
            dreq = fcl.DistanceRequest(enable_nearest_points=True)
            dres = fcl.DistanceResult()
            d = fcl.distance(link, obs, dreq, dres)
            p_WA, p_WB = _nearest_points_W(dres, d, (p_WL, R_WL), (p_WO, R_WO))
            # Surfaces apart but one body inside the other: fcl sees no triangle cross.
            v_W = R_WL @ mesh_L.vertices[0] + p_WL
            inside = bool(obs_W.contains(v_W[None])[0]) or bool(
                mesh_L.contains(((obs_W.vertices[0] - p_WL) @ R_WL)[None])[0]
            )
            cand = Clearance(
                0.0 if inside else float(d), 0.0, inside, arm.link_name(li), p_WA, p_WB
            )
        if best is None or _worse(cand, best):
            best = cand
    if best is None:
        raise ValueError(f"{arm.urdf} has no collision geometry to check against")
    return best


def _nearest_points_W(
    dres: fcl.DistanceResult,
    d: float,
    X_WA: tuple[np.ndarray, np.ndarray],
    X_WB: tuple[np.ndarray, np.ndarray],
) -> tuple[np.ndarray, np.ndarray]:
    # python-fcl 0.7 is inconsistent: mesh-vs-sphere gives nearest points in each object's
    # own frame, mesh-vs-box and mesh-vs-mesh in world. Take the reading whose points are
    # ``d`` apart.
    a, b = (np.asarray(x, float) for x in dres.nearest_points)
    own = (X_WA[1] @ a + X_WA[0], X_WB[1] @ b + X_WB[0])
    if abs(np.linalg.norm(own[0] - own[1]) - d) < abs(np.linalg.norm(a - b) - d):
        return own
    return a, b


def _worse(a: Clearance, b: Clearance) -> bool:
    if a.overlapping != b.overlapping:
        return a.overlapping
    if a.overlapping:
        return a.penetration > b.penetration
    return a.distance < b.distance


def _pose(p_W: np.ndarray, R_W: np.ndarray) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3] = R_W
    X[:3, 3] = p_W
    return X


# -- spawning ---------------------------------------------------------------------------------
def spawn(
    sim: Simulator,
    shape: Shape,
    p_WO: np.ndarray,
    R_WO: np.ndarray | None = None,
    mass: float = 0.0,
    arms: Arm | list[Arm] | None = None,
    min_clearance: float = DEFAULT_CLEARANCE,
    name: str | None = None,
    rgba: tuple[float, float, float, float] = (0.8, 0.3, 0.2, 1.0),
) -> Obstacle:
    """Create ``shape`` at ``p_WO`` (3,) m / ``R_WO`` (3, 3); fixed when ``mass`` is 0 (kg).

    Every arm in ``arms`` must clear it by ``min_clearance`` m, else ``ValueError``. A fixed
    mesh collides as its triangles; a moving one as its convex hull (PyBullet's rule).
    """
    if not (np.isfinite(mass) and mass >= 0.0):
        raise ValueError(f"mass must be >= 0 kg, got {mass}")
    p_WO = np.asarray(p_WO, float).reshape(3)
    R_WO = np.eye(3) if R_WO is None else np.asarray(R_WO, float).reshape(3, 3)
    if not (np.all(np.isfinite(p_WO)) and np.all(np.isfinite(R_WO))):
        raise ValueError("obstacle pose must be finite")
    if isinstance(shape, Mesh) and not Path(shape.path).is_file():
        raise FileNotFoundError(f"mesh file not found: {str(shape.path)!r}")
    for arm in [arms] if isinstance(arms, Arm) else (arms or []):
        cl = clearance(arm, shape, p_WO, R_WO)
        if cl.overlapping or cl.distance < min_clearance:
            what = (
                f"overlaps link {cl.link!r} (penetration {cl.penetration * 1e3:.1f} mm)"
                if cl.overlapping
                else f"is {cl.distance * 1e3:.1f} mm from link {cl.link!r}, "
                f"less than the {min_clearance * 1e3:.1f} mm clearance"
            )
            raise ValueError(
                f"obstacle {shape} at {np.round(p_WO, 4).tolist()} {what} of arm {arm.name!r} "
                f"in its current configuration; move it or the arm"
            )
    c = sim.client
    if isinstance(shape, Box):
        kw = dict(shapeType=p.GEOM_BOX, halfExtents=list(map(float, shape.half_extents)))
        col = c.createCollisionShape(**kw)
        vis = c.createVisualShape(rgbaColor=rgba, **kw)
    elif isinstance(shape, Sphere):
        col = c.createCollisionShape(p.GEOM_SPHERE, radius=shape.radius)
        vis = c.createVisualShape(p.GEOM_SPHERE, radius=shape.radius, rgbaColor=rgba)
    elif isinstance(shape, Cylinder):
        col = c.createCollisionShape(p.GEOM_CYLINDER, radius=shape.radius, height=shape.length)
        vis = c.createVisualShape(
            p.GEOM_CYLINDER, radius=shape.radius, length=shape.length, rgbaColor=rgba
        )
    elif isinstance(shape, Mesh):
        scale = [float(shape.scale)] * 3
        flags = p.GEOM_FORCE_CONCAVE_TRIMESH if mass == 0.0 else 0
        col = c.createCollisionShape(
            p.GEOM_MESH, fileName=str(shape.path), meshScale=scale, flags=flags
        )
        vis = c.createVisualShape(
            p.GEOM_MESH, fileName=str(shape.path), meshScale=scale, rgbaColor=rgba
        )
    else:
        raise TypeError(f"not a shape: {shape!r}")
    quat = _quat_from_matrix(R_WO)
    body = c.createMultiBody(
        baseMass=float(mass),
        baseCollisionShapeIndex=col,
        baseVisualShapeIndex=vis,
        basePosition=p_WO.tolist(),
        baseOrientation=quat,
    )
    name = name or f"obstacle{body}"
    sim.add_body(name, body)
    return Obstacle(name=name, id=body, shape=shape, p_WO=p_WO, R_WO=R_WO, mass=float(mass))


def _quat_from_matrix(R: np.ndarray) -> list[float]:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_quat().tolist()  # x, y, z, w like PyBullet
