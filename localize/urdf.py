"""URDF parsing into a flat kinematic chain (arrays), with yourdfpy doing the XML.

The chain lists every link in topological order (parents before children). Link ``l`` hangs
from its parent through the joint whose frame is the link frame itself (URDF convention):
``X_WL[l] = X_WL[parent[l]] @ X_PJ[l] @ motion(q[q_index[l]])``. Mimic joints count as
independent joints, as in PyBullet.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
import yourdfpy

FIXED, REVOLUTE, PRISMATIC = 0, 1, 2
_TYPES = {"fixed": FIXED, "revolute": REVOLUTE, "continuous": REVOLUTE, "prismatic": PRISMATIC}


@dataclass(frozen=True)
class Chain:
    """A robot's kinematic tree as arrays; ``L`` links, ``n`` movable joints.

    link_names (L,), parent (L,) int (-1 for the root), X_PJ (L, 4, 4) joint origin in the
    parent link frame, joint_type (L,) int, axis_J (L, 3) unit joint axis in the joint frame,
    q_index (L,) int index into q of the link's parent joint (-1 when fixed or root),
    joint_names (n,), child_of_joint (n,) link index moved by each joint, lower/upper (n,)
    position limits (rad or m; ±inf for continuous), velocity/effort (n,) limits,
    ancestors (L, n) bool: joint j moves link l.
    """

    link_names: tuple[str, ...]
    parent: np.ndarray
    X_PJ: np.ndarray
    joint_type: np.ndarray
    axis_J: np.ndarray
    q_index: np.ndarray
    joint_names: tuple[str, ...]
    child_of_joint: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    ancestors: np.ndarray

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def n_links(self) -> int:
        return len(self.link_names)

    def arrays(self) -> tuple[np.ndarray, ...]:
        """The arrays compiled kinematics take, contiguous and typed: (X_PJ, joint_type,
        axis_J, q_index, parent, child_of_joint, ancestors)."""
        return (
            np.ascontiguousarray(self.X_PJ, dtype=float),
            np.ascontiguousarray(self.joint_type, dtype=np.int64),
            np.ascontiguousarray(self.axis_J, dtype=float),
            np.ascontiguousarray(self.q_index, dtype=np.int64),
            np.ascontiguousarray(self.parent, dtype=np.int64),
            np.ascontiguousarray(self.child_of_joint, dtype=np.int64),
            np.ascontiguousarray(self.ancestors, dtype=np.bool_),
        )

    def link_index(self, name: str) -> int:
        """Index of link ``name``; ``ValueError`` listing the links when unknown."""
        try:
            return self.link_names.index(name)
        except ValueError:
            raise ValueError(f"unknown link {name!r}; links are {list(self.link_names)}") from None


def resolve_mesh_path(fname: str, urdf_dir: Path) -> str:
    """File a URDF mesh reference points to; the first candidate that exists.

    ``package://a/b.obj`` is tried as PyBullet reads it (``a/b.obj`` next to the URDF) and as
    ROS does (package ``a``, file ``b.obj`` somewhere above the URDF); ``file://`` and plain
    paths relative to the URDF. Returns the PyBullet-style candidate when none exists, so the
    error names a concrete path.
    """
    rest = fname
    for prefix in ("package://", "file://"):
        if rest.startswith(prefix):
            rest = rest[len(prefix):]
            break
    cands = [urdf_dir / rest, Path(rest)]
    if fname.startswith("package://"):
        parts = Path(rest).parts[1:]
        if parts:
            tail = Path(*parts)
            cands += [d / tail for d in (urdf_dir, *urdf_dir.parents)]
    for c in cands:
        if c.is_file():
            return str(c)
    return str(cands[0])


def load_urdf(path: str | Path) -> tuple[yourdfpy.URDF, Chain]:
    """Parse the URDF at ``path`` (meshes are not loaded here) into ``(urdf, chain)``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"URDF not found: {path}")
    try:
        urdf = yourdfpy.URDF.load(
            str(path),
            build_scene_graph=False,
            load_meshes=False,
            load_collision_meshes=False,
            filename_handler=partial(resolve_mesh_path, urdf_dir=path.resolve().parent),
        )
    except Exception as e:  # yourdfpy raises lxml / its own errors with terse messages
        raise ValueError(f"cannot parse URDF {path}: {e}") from e
    return urdf, chain_from_urdf(urdf.robot, str(path))


def chain_from_urdf(robot: yourdfpy.Robot, source: str = "URDF") -> Chain:
    """Build the :class:`Chain` of a parsed yourdfpy ``Robot``."""
    links = [lk.name for lk in robot.links]
    if not links:
        raise ValueError(f"{source} has no links")
    joint_of_child: dict[str, yourdfpy.Joint] = {}
    for j in robot.joints:
        if j.type not in _TYPES:
            raise ValueError(f"{source}: joint {j.name!r} has unsupported type {j.type!r}")
        if j.child in joint_of_child:
            raise ValueError(f"{source}: link {j.child!r} has two parent joints")
        joint_of_child[j.child] = j
    roots = [lk for lk in links if lk not in joint_of_child]
    if len(roots) != 1:
        raise ValueError(f"{source}: expected one root link, found {roots}")

    children: dict[str, list[str]] = {lk: [] for lk in links}
    for j in robot.joints:
        children[j.parent].append(j.child)
    # depth-first, children in URDF joint order: the order PyBullet numbers its links in
    order: list[str] = []
    stack = [roots[0]]
    while stack:
        lk = stack.pop()
        order.append(lk)
        stack.extend(reversed(children[lk]))

    L = len(order)
    idx = {lk: i for i, lk in enumerate(order)}
    parent = -np.ones(L, dtype=np.int64)
    X_PJ = np.tile(np.eye(4), (L, 1, 1))
    jtype = np.zeros(L, dtype=np.int64)
    axis = np.zeros((L, 3))
    q_index = -np.ones(L, dtype=np.int64)
    names, child_of, lo, hi, vel, eff = [], [], [], [], [], []
    for i, lk in enumerate(order):
        j = joint_of_child.get(lk)
        if j is None:
            continue
        parent[i] = idx[j.parent]
        if j.origin is not None:
            X_PJ[i] = np.asarray(j.origin, dtype=float)
        jtype[i] = _TYPES[j.type]
        if jtype[i] == FIXED:
            continue
        a = np.asarray(j.axis if j.axis is not None else (1.0, 0.0, 0.0), dtype=float)
        norm = np.linalg.norm(a)
        if not np.isfinite(norm) or norm == 0:
            raise ValueError(f"{source}: joint {j.name!r} has a zero or invalid axis {a}")
        axis[i] = a / norm
        q_index[i] = len(names)
        names.append(j.name)
        child_of.append(i)
        lim = j.limit
        if j.type == "continuous" or lim is None or lim.lower is None or lim.upper is None:
            lo.append(-np.inf)
            hi.append(np.inf)
        else:
            lo.append(float(lim.lower))
            hi.append(float(lim.upper))
        vel.append(float(lim.velocity) if lim is not None and lim.velocity else np.inf)
        eff.append(float(lim.effort) if lim is not None and lim.effort else np.inf)

    n = len(names)
    anc = np.zeros((L, n), dtype=bool)
    for i in range(L):
        if parent[i] >= 0:
            anc[i] = anc[parent[i]]
            if q_index[i] >= 0:
                anc[i, q_index[i]] = True
    return Chain(
        link_names=tuple(order),
        parent=parent,
        X_PJ=X_PJ,
        joint_type=jtype,
        axis_J=axis,
        q_index=q_index,
        joint_names=tuple(names),
        child_of_joint=np.asarray(child_of, dtype=np.int64),
        lower=np.asarray(lo),
        upper=np.asarray(hi),
        velocity=np.asarray(vel),
        effort=np.asarray(eff),
        ancestors=anc,
    )
