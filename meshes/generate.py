"""Generate the link meshes and URDFs shipped in ``touchloc.meshes``.

Run ``python -m touchloc.meshes.generate [planar|curved|panda|all] [--out DIR]``.
Every file is written deterministically (fixed float formatting, no timestamps),
so regenerating into a clean directory reproduces the committed bytes.

Units are SI throughout: metres, kilograms, kg·m².
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import trimesh

HERE = Path(__file__).resolve().parent

# Positions are written with 1 µm resolution: far below any contact accuracy we
# care about, and it keeps the OBJ files small and their bytes reproducible.
OBJ_DECIMALS = 6

# ---------------------------------------------------------------------------
# formatting and writers
# ---------------------------------------------------------------------------


def fmt(x: float, digits: int = 9) -> str:
    """Format a float with ``digits`` significant digits, never '-0'."""
    s = f"{float(x):.{digits}g}"
    if s in ("-0", "-0.0"):
        s = "0"
    return s


def fmt_vec(v: Sequence[float], digits: int = 9) -> str:
    """Space-separated ``fmt`` of a vector."""
    return " ".join(fmt(x, digits) for x in v)


def quantize_mesh(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Round vertices to the OBJ resolution and merge coincident ones.

    The mesh returned is exactly what a reader of our OBJ file gets back, so mass
    properties computed from it match the shipped file. Faces that collapse to
    an edge after rounding are removed.
    """
    v = np.round(np.asarray(mesh.vertices, dtype=np.float64), OBJ_DECIMALS) + 0.0
    f = np.asarray(mesh.faces, dtype=np.int64)
    uniq, inverse = np.unique(v, axis=0, return_inverse=True)
    f = inverse.reshape(-1)[f]
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    f = f[keep]
    used = np.unique(f)
    remap = np.full(len(uniq), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return trimesh.Trimesh(uniq[used], remap[f], process=False)


def obj_text(parts: Sequence[trimesh.Trimesh], names: Sequence[str], header: str = "") -> str:
    """OBJ text of ``parts`` (one ``o`` object each), vertices merged per part."""
    lines = [f"# {line}" for line in header.splitlines()] if header else []
    offset = 1
    for mesh, name in zip(parts, names, strict=True):
        mesh = quantize_mesh(mesh)
        lines.append(f"o {name}")
        d = OBJ_DECIMALS
        lines.extend(
            "v " + " ".join(("0." + "0" * d) if abs(c) < 0.5 * 10**-d else f"{c:.{d}f}" for c in p)
            for p in mesh.vertices
        )
        lines.extend(f"f {a + offset} {b + offset} {c + offset}" for a, b, c in mesh.faces)
        offset += len(mesh.vertices)
    return "\n".join(lines) + "\n"


def write_obj(
    path: Path, parts: Sequence[trimesh.Trimesh], names: Sequence[str], header: str = ""
) -> None:
    """Write ``parts`` to ``path`` as one OBJ with one object per part."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(obj_text(parts, names, header))


def load_obj(path: Path | str) -> trimesh.Trimesh:
    """Load an OBJ we wrote as a single mesh, without trimesh's processing."""
    mesh = trimesh.load(str(path), force="mesh", process=False)
    return trimesh.Trimesh(mesh.vertices, mesh.faces, process=True)


def mass_properties(mesh: trimesh.Trimesh, density: float) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass kg, COM (3,) m, inertia (3, 3) kg·m² about the COM, link axes)."""
    mesh = mesh.copy()
    mesh.density = density
    return float(mesh.mass), np.asarray(mesh.center_mass), np.asarray(mesh.moment_inertia)


def inertial_xml(mass: float, com: Sequence[float], inertia: np.ndarray, indent: str) -> str:
    """URDF ``<inertial>`` element text (origin at the COM, link-frame axes)."""
    i = np.asarray(inertia)
    return (
        f"{indent}<inertial>\n"
        f'{indent}  <origin xyz="{fmt_vec(com, 6)}" rpy="0 0 0"/>\n'
        f'{indent}  <mass value="{fmt(mass, 6)}"/>\n'
        f'{indent}  <inertia ixx="{fmt(i[0, 0], 6)}" ixy="{fmt(i[0, 1], 6)}" '
        f'ixz="{fmt(i[0, 2], 6)}" iyy="{fmt(i[1, 1], 6)}" iyz="{fmt(i[1, 2], 6)}" '
        f'izz="{fmt(i[2, 2], 6)}"/>\n'
        f"{indent}</inertial>\n"
    )


# ---------------------------------------------------------------------------
# (a) the paper's planar arm
# ---------------------------------------------------------------------------

PLANAR_LINK_LENGTH = 1.0
PLANAR_HALF_WIDTH = 0.1
PLANAR_THICKNESS = 0.05
PLANAR_DENSITY = 1000.0
PLANAR_LINKS = ("link1", "link2", "link3")


def planar_link_mesh(
    length: float = PLANAR_LINK_LENGTH,
    half_width: float = PLANAR_HALF_WIDTH,
    thickness: float = PLANAR_THICKNESS,
) -> trimesh.Trimesh:
    """Triangular prism O=(0,0), A=(L,+w), B=(L,-w), extruded ±thickness/2 in z.

    Returns a closed, outward-wound (8 faces, 6 vertices) mesh in the link frame.
    """
    h = 0.5 * thickness
    tri = np.array([[0.0, 0.0], [length, half_width], [length, -half_width]])
    v = np.vstack([np.column_stack([tri, np.full(3, -h)]), np.column_stack([tri, np.full(3, h)])])
    # 0,1,2 = O,A,B at z=-h; 3,4,5 = O,A,B at z=+h
    f = np.array(
        [
            [3, 5, 4],  # top, +z (O,B,A is counter-clockwise seen from +z)
            [0, 1, 2],  # bottom, -z
            [0, 3, 4],  # OA side, "upper"
            [0, 4, 1],
            [0, 2, 5],  # OB side, "lower"
            [0, 5, 3],
            [1, 4, 5],  # AB side, the short end
            [1, 5, 2],
        ]
    )
    mesh = trimesh.Trimesh(v, f, process=False)
    assert mesh.is_watertight and mesh.volume > 0
    return mesh


def planar_features() -> list[dict]:
    """The paper's six features f1..f6: the long faces OA/OB of each link.

    Each dict has ``index`` (1-based, paper numbering f(2k-1) upper, f(2k) lower),
    ``link``, ``face`` ('upper'/'lower'), ``start`` and ``end`` (3,) endpoints in
    the link frame (start is O) and ``normal`` (3,) outward unit normal, z = 0.
    """
    L, w = PLANAR_LINK_LENGTH, PLANAR_HALF_WIDTH
    out = []
    for k, link in enumerate(PLANAR_LINKS):
        for j, (face, sign) in enumerate((("upper", 1.0), ("lower", -1.0))):
            n = np.array([-w, sign * L, 0.0]) / np.hypot(w, L)
            out.append(
                {
                    "index": 2 * k + 1 + j,
                    "link": link,
                    "face": face,
                    "start": np.zeros(3),
                    "end": np.array([L, sign * w, 0.0]),
                    "normal": n,
                }
            )
    return out


def generate_planar(out: Path) -> list[Path]:
    """Write ``planar/planar_arm.urdf`` and ``planar/link{1,2,3}.obj`` under ``out``."""
    d = out / "planar"
    mesh = planar_link_mesh()
    written = []
    for link in PLANAR_LINKS:
        p = d / f"{link}.obj"
        write_obj(p, [mesh], [link], header=f"touchloc planar arm {link}: generated, do not edit")
        written.append(p)
    mass, com, inertia = mass_properties(load_obj(d / "link1.obj"), PLANAR_DENSITY)

    body = ['<?xml version="1.0"?>', "<!-- generated by touchloc.meshes.generate; do not edit -->"]
    body.append('<robot name="planar_arm">')
    # a fixed base still gets an inertial: PyBullet warns on every load of a link without one
    body.append('  <link name="base">')
    body.append('    <inertial><origin xyz="0 0 0"/><mass value="1"/>'
                '<inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial>')
    body.append('  </link>')
    parents = ("base", *PLANAR_LINKS[:-1])
    for i, link in enumerate(PLANAR_LINKS):
        geom = f'      <geometry><mesh filename="{link}.obj"/></geometry>\n'
        body.append(
            f'  <link name="{link}">\n'
            + inertial_xml(mass, com, inertia, "    ")
            + "    <visual>\n" + geom + "    </visual>\n"
            + "    <collision>\n" + geom + "    </collision>\n"
            + "  </link>"
        )
        x = 0.0 if i == 0 else PLANAR_LINK_LENGTH
        body.append(
            f'  <joint name="joint{i + 1}" type="continuous">\n'
            f'    <parent link="{parents[i]}"/>\n'
            f'    <child link="{link}"/>\n'
            f'    <origin xyz="{fmt(x)} 0 0" rpy="0 0 0"/>\n'
            '    <axis xyz="0 0 1"/>\n'
            '    <limit effort="100" velocity="10"/>\n'
            '    <dynamics damping="0" friction="0"/>\n'
            "  </joint>"
        )
    body.append("</robot>")
    urdf = d / "planar_arm.urdf"
    urdf.write_text("\n".join(body) + "\n")
    return [urdf, *written]


# ---------------------------------------------------------------------------
# (b) our curved-link 7-DoF arm
# ---------------------------------------------------------------------------

N_AROUND = 48  # vertices per ring around a tube
CURVED_DENSITY = 1000.0  # kg/m³; overridden below once volumes are known
Y = np.array([0.0, 1.0, 0.0])


def ring_mesh(
    centers: np.ndarray, radii: np.ndarray, e1: np.ndarray, e2: np.ndarray, n_around: int
) -> tuple[trimesh.Trimesh, list[np.ndarray]]:
    """Closed mesh through a sequence of circles, first and last of radius 0 (poles).

    centers (R, 3), radii (R,), e1/e2 (R, 3) orthonormal in-plane axes per ring.
    Returns the outward-wound mesh and, per ring, the indices of its vertices.
    """
    phi = 2.0 * np.pi * np.arange(n_around) / n_around
    c, s = np.cos(phi), np.sin(phi)
    verts, rings = [], []
    n = 0
    for k in range(len(centers)):
        if radii[k] == 0.0:
            verts.append(centers[k][None, :])
            rings.append(np.array([n]))
            n += 1
        else:
            pts = centers[k] + radii[k] * (c[:, None] * e1[k] + s[:, None] * e2[k])
            verts.append(pts)
            rings.append(np.arange(n, n + n_around))
            n += n_around
    faces = []
    j = np.arange(n_around)
    jn = (j + 1) % n_around
    for a, b in zip(rings[:-1], rings[1:], strict=True):
        if len(a) == 1:
            faces.append(np.column_stack([np.full(n_around, a[0]), b[jn], b[j]]))
        elif len(b) == 1:
            faces.append(np.column_stack([a[j], a[jn], np.full(n_around, b[0])]))
        else:
            faces.append(np.column_stack([a[j], a[jn], b[jn]]))
            faces.append(np.column_stack([a[j], b[jn], b[j]]))
    mesh = trimesh.Trimesh(np.vstack(verts), np.vstack(faces), process=False)
    if mesh.volume < 0:
        mesh.invert()
    return mesh, rings


def _arc_spine(p0: np.ndarray, p1: np.ndarray, sagitta: float, bulge: np.ndarray, n: int):
    """Points (n, 3), unit tangents (n, 3) and arc length of a circular arc p0→p1.

    The arc lies in the plane of the chord and ``bulge`` and deviates from the
    chord by ``sagitta`` at its middle (0 gives a straight segment).
    """
    chord = p1 - p0
    c = np.linalg.norm(chord)
    u = chord / c
    if sagitta == 0.0:
        s = np.linspace(0.0, 1.0, n)
        return p0 + s[:, None] * chord, np.tile(u, (n, 1)), c
    b = bulge - np.dot(bulge, u) * u
    b /= np.linalg.norm(b)
    radius = (0.25 * c * c + sagitta * sagitta) / (2.0 * sagitta)
    half = np.arcsin(0.5 * c / radius)
    centre = p0 + 0.5 * chord - (radius - sagitta) * b
    th = np.linspace(-half, half, n)
    pts = centre + radius * (np.cos(th)[:, None] * b + np.sin(th)[:, None] * u)
    tan = -np.sin(th)[:, None] * b + np.cos(th)[:, None] * u
    return pts, tan, 2.0 * half * radius


def tube_mesh(
    p0: Sequence[float],
    p1: Sequence[float],
    r0: float,
    r1: float,
    sagitta: float = 0.0,
    bulge: Sequence[float] = (1.0, 0.0, 0.0),
    n_body: int = 8,
    n_cap: int = 12,
    n_around: int = N_AROUND,
) -> tuple[trimesh.Trimesh, list[np.ndarray]]:
    """Smooth rounded tube from p0 (radius r0) to p1 (radius r1), m.

    The surface is the envelope of spheres whose centres run along a circular
    arc (sagitta > 0: a bent, partly concave tube) or a straight segment (a
    tapered capsule, convex), with the radius linear in arc length; the end
    caps are the end spheres, so the surface is tangent-continuous. The arc must
    lie in a plane perpendicular to y. Returns the mesh and its rings' vertex
    indices, first ring (the p0 pole) first.
    """
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    pts, tan, length = _arc_spine(p0, p1, sagitta, np.asarray(bulge, float), n_body + 1)
    dr = (r1 - r0) / length  # dr/ds
    sin_b = -dr  # tilt of the envelope's normal towards +tangent
    cos_b = np.sqrt(1.0 - sin_b * sin_b)
    beta = np.arcsin(sin_b)
    centers, radii, tans = [], [], []
    # start cap: polar angle from the -t pole up to pi/2 + beta
    for a in np.linspace(0.0, 0.5 * np.pi + beta, n_cap + 1):
        centers.append(p0 - r0 * np.cos(a) * tan[0])
        radii.append(r0 * np.sin(a))
        tans.append(tan[0])
    radii[0] = 0.0
    # body: characteristic circles of the sphere family, interior rings only
    for i in range(1, n_body):
        r = r0 + (r1 - r0) * i / n_body
        centers.append(pts[i] + r * sin_b * tan[i])
        radii.append(r * cos_b)
        tans.append(tan[i])
    # end cap: polar angle from the +t pole, pi/2 - beta down to 0
    for a in np.linspace(0.5 * np.pi - beta, 0.0, n_cap + 1):
        centers.append(p1 + r1 * np.cos(a) * tan[-1])
        radii.append(r1 * np.sin(a))
        tans.append(tan[-1])
    radii[-1] = 0.0
    tans = np.asarray(tans)
    e2 = np.tile(Y, (len(tans), 1))
    e1 = np.cross(e2, tans)
    return ring_mesh(np.asarray(centers), np.asarray(radii), e1, e2, n_around)


def revolve_mesh(profile: np.ndarray, n_around: int = N_AROUND) -> trimesh.Trimesh:
    """Surface of revolution about z of ``profile`` (K, 2) = (rho, z) rows, m.

    The first and last rows must have rho = 0 (the poles on the axis).
    """
    k = len(profile)
    centers = np.column_stack([np.zeros(k), np.zeros(k), profile[:, 1]])
    e1 = np.tile([1.0, 0.0, 0.0], (k, 1))
    e2 = np.tile([0.0, 1.0, 0.0], (k, 1))
    return ring_mesh(centers, profile[:, 0].astype(float), e1, e2, n_around)[0]


def convex_slabs(mesh: trimesh.Trimesh, rings: list[np.ndarray], n_pieces: int) -> list:
    """Split a ring-built tube into ``n_pieces`` convex hulls of consecutive rings.

    Neighbouring pieces share their boundary ring, so the union covers the tube
    without gaps; every hull vertex lies on the smooth surface and the hull of a
    short bent slab bulges past the concave side only by a fraction of a mm.
    """
    bounds = np.linspace(0, len(rings) - 1, n_pieces + 1).round().astype(int)
    pieces = []
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        idx = np.concatenate(rings[a : b + 1])
        pieces.append(trimesh.convex.convex_hull(mesh.vertices[idx]))
    return pieces


# Kinematics of the curved arm at q = 0: every link frame is parallel to the
# world, joint i sits at CURVED_JOINT_Z[i] above joint i-1 (joint 1 above the
# base origin), axes alternate z, y, z, y, z, y, z like a KUKA iiwa.
CURVED_JOINT_OFFSETS = (0.16, 0.18, 0.21, 0.20, 0.20, 0.20, 0.10)  # base→J1, J1→J2, ...
CURVED_FLANGE = 0.06  # J7 → flange
CURVED_AXES = ("z", "y", "z", "y", "z", "y", "z")
# Limits after the KUKA LBR iiwa 14 R820 datasheet: ±170/120/170/120/170/120/175 deg,
# torques 320/320/176/176/110/40/40 N·m, speeds 85/85/100/75/130/135/135 deg/s.
CURVED_LIMITS_DEG = (170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 175.0)
CURVED_EFFORT = (320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0)
CURVED_VELOCITY_DEG = (85.0, 85.0, 100.0, 75.0, 130.0, 135.0, 135.0)
CURVED_DAMPING = 0.5
CURVED_TARGET_MASS = 17.5  # kg, moving links and base together


def curved_link_specs() -> dict[str, dict]:
    """Per link: tube parameters in its own frame and how many convex pieces.

    Links 2, 4, 6 are the elbows: bent tubes bulging alternately to +x and -x;
    1, 3, 5, 7 are tapered capsules. Radii taper from 7 cm to 4 cm.
    """
    o = CURVED_JOINT_OFFSETS
    return {
        "link1": dict(p0=(0, 0, 0.0), p1=(0, 0, o[1]), r0=0.070, r1=0.066, n_body=10),
        "link2": dict(
            p0=(0, 0, 0), p1=(0, 0, o[2]), r0=0.064, r1=0.060, sagitta=0.05,
            bulge=(1, 0, 0), n_body=28, pieces=8,
        ),
        "link3": dict(p0=(0, 0, 0), p1=(0, 0, o[3]), r0=0.060, r1=0.056, n_body=10),
        "link4": dict(
            p0=(0, 0, 0), p1=(0, 0, o[4]), r0=0.055, r1=0.051, sagitta=0.05,
            bulge=(-1, 0, 0), n_body=28, pieces=8,
        ),
        "link5": dict(p0=(0, 0, 0), p1=(0, 0, o[5]), r0=0.050, r1=0.047, n_body=10),
        "link6": dict(
            p0=(0, 0, 0), p1=(0, 0, o[6]), r0=0.046, r1=0.044, sagitta=0.02,
            bulge=(1, 0, 0), n_body=20, pieces=6,
        ),
        "link7": dict(p0=(0, 0, 0), p1=(0, 0, CURVED_FLANGE), r0=0.043, r1=0.040, n_body=6),
    }


def curved_base_mesh() -> trimesh.Trimesh:
    """Base (link0): a flat-bottomed cylinder, r = 8 cm, with a rounded top edge."""
    h, r, fillet = CURVED_JOINT_OFFSETS[0] - 0.02, 0.08, 0.02
    rows = [(0.0, 0.0), (0.03, 0.0), (0.06, 0.0), (r, 0.0)]
    rows += [(r, z) for z in np.linspace(0.0, h - fillet, 8)[1:]]
    for a in np.linspace(0.0, 0.5 * np.pi, 9)[1:]:
        rows.append((r - fillet + fillet * np.cos(a), h - fillet + fillet * np.sin(a)))
    rows += [(0.04, h), (0.0, h)]
    return revolve_mesh(np.array(rows, dtype=float))


def generate_curved(out: Path) -> list[Path]:
    """Write ``curved/curved_arm.urdf`` with visual and collision OBJs under ``out``."""
    d = out / "curved"
    written = []
    links = {"link0": (curved_base_mesh(), None)}
    for name, spec in curved_link_specs().items():
        spec = dict(spec)
        pieces = spec.pop("pieces", 1)
        links[name] = (*tube_mesh(**spec), pieces)

    visuals, collisions = {}, {}
    for name, item in links.items():
        mesh = item[0]
        vis = d / "visual" / f"{name}.obj"
        write_obj(vis, [mesh], [name], header=f"touchloc curved arm {name}: generated, do not edit")
        visuals[name] = load_obj(vis)
        if name == "link0":
            parts = [trimesh.convex.convex_hull(mesh.vertices)]
        else:
            _, rings, n_pieces = item
            parts = convex_slabs(mesh, rings, n_pieces) if n_pieces > 1 else [mesh]
        col = d / "collision" / f"{name}.obj"
        write_obj(
            col, parts, [f"{name}_hull{i}" for i in range(len(parts))],
            header=f"touchloc curved arm {name}: convex pieces for the simulator",
        )
        collisions[name] = parts
        written += [vis, col]

    volume = sum(m.volume for m in visuals.values())
    # one density for the whole arm, rounded so the URDF does not change with
    # tessellation noise in the last digits
    density = round(CURVED_TARGET_MASS / volume, -1)

    body = ['<?xml version="1.0"?>', "<!-- generated by touchloc.meshes.generate; do not edit -->"]
    body.append('<robot name="curved_arm">')
    body.append(f"  <!-- uniform density {fmt(density)} kg/m^3, inertials from visual meshes -->")
    for name in links:
        mass, com, inertia = mass_properties(visuals[name], density)
        body.append(
            f'  <link name="{name}">\n'
            + inertial_xml(mass, com, inertia, "    ")
            + f'    <visual>\n      <geometry><mesh filename="visual/{name}.obj"/></geometry>\n'
            + '      <material name="grey"><color rgba="0.8 0.8 0.82 1"/></material>\n'
            + "    </visual>\n"
            + f'    <collision>\n      <geometry><mesh filename="collision/{name}.obj"/>'
            + "</geometry>\n    </collision>\n"
            + "  </link>"
        )
        if name == "link0":
            continue
        i = int(name[4:]) - 1
        axis = "0 0 1" if CURVED_AXES[i] == "z" else "0 1 0"
        lim = np.deg2rad(CURVED_LIMITS_DEG[i])
        body.append(
            f'  <joint name="joint{i + 1}" type="revolute">\n'
            f'    <parent link="link{i}"/>\n'
            f'    <child link="{name}"/>\n'
            f'    <origin xyz="0 0 {fmt(CURVED_JOINT_OFFSETS[i])}" rpy="0 0 0"/>\n'
            f'    <axis xyz="{axis}"/>\n'
            f'    <limit lower="{fmt(-lim, 6)}" upper="{fmt(lim, 6)}" '
            f'effort="{fmt(CURVED_EFFORT[i])}" '
            f'velocity="{fmt(np.deg2rad(CURVED_VELOCITY_DEG[i]), 6)}"/>\n'
            f'    <dynamics damping="{fmt(CURVED_DAMPING)}" friction="0"/>\n'
            "  </joint>"
        )
    body.append("</robot>")
    urdf = d / "curved_arm.urdf"
    urdf.write_text("\n".join(body) + "\n")
    return [urdf, *written]



# ---------------------------------------------------------------------------
# (c) the Franka Emika Panda, from pybullet_data
# ---------------------------------------------------------------------------

PANDA_LINKS = ("link0", "link1", "link2", "link3", "link4", "link5", "link6", "link7", "hand",
               "finger")
# vhacd settings: a few seconds per link on one core, 4-16 pieces per link
VHACD_PARAMS = dict(
    resolution=400000, depth=32, concavity=0.0005, planeDownsampling=2, convexhullDownsampling=2,
    alpha=0.05, beta=0.05, gamma=0.0005, maxNumVerticesPerCH=128, minVolumePerCH=0.0001,
)

# Identified inertial parameters (Gaz, Cognetti, Oliva, Robuffo Giordano, De Luca,
# "Dynamic identification of the Franka Emika Panda robot with retrieval of
# feasible parameters using penalty-based optimization", RA-L 2019), as published
# in franka_description: link -> (mass kg, COM (3,) m, [ixx, ixy, ixz, iyy, iyz,
# izz] kg·m²), all in the URDF link frame, inertia about the COM.
PANDA_INERTIALS: dict[str, tuple[float, tuple, tuple]] = {
    "panda_link1": (4.970684, (3.875e-03, 2.081e-03, -4.762e-02),
                    (7.0337e-01, -1.3900e-04, 6.7720e-03, 7.0661e-01, 1.9169e-02, 9.1170e-03)),
    "panda_link2": (0.646926, (-3.141e-03, -2.872e-02, 3.495e-03),
                    (7.9620e-03, -3.9250e-03, 1.0254e-02, 2.8110e-02, 7.0400e-04, 2.5995e-02)),
    "panda_link3": (3.228604, (2.7518e-02, 3.9252e-02, -6.6502e-02),
                    (3.7242e-02, -4.7610e-03, -1.1396e-02, 3.6155e-02, -1.2805e-02, 1.0830e-02)),
    "panda_link4": (3.587895, (-5.317e-02, 1.04419e-01, 2.7454e-02),
                    (2.5853e-02, 7.7960e-03, -1.3320e-03, 1.9552e-02, 8.6410e-03, 2.8323e-02)),
    "panda_link5": (1.225946, (-1.1953e-02, 4.1065e-02, -3.8437e-02),
                    (3.5549e-02, -2.1170e-03, -4.0370e-03, 2.9474e-02, 2.2900e-04, 8.6270e-03)),
    "panda_link6": (1.666555, (6.0149e-02, -1.4117e-02, -1.0517e-02),
                    (1.9640e-03, 1.0900e-04, -1.1580e-03, 4.3540e-03, 3.4100e-04, 5.4330e-03)),
    "panda_link7": (7.35522e-01, (1.0517e-02, -4.252e-03, 6.1597e-02),
                    (1.2516e-02, -4.2800e-04, -1.1960e-03, 1.0027e-02, -7.4100e-04, 4.8150e-03)),
    # not identified by Gaz et al.; franka_description's values
    "panda_link0": (0.629769, (-4.1018e-02, -1.4e-04, 4.9974e-02),
                    (3.15e-03, 8.2904e-07, 1.5e-04, 3.88e-03, 8.2299e-06, 4.285e-03)),
    "panda_hand": (0.73, (-0.01, 0.0, 0.03), (0.001, 0.0, 0.0, 0.0025, 0.0, 0.0017)),
    "panda_leftfinger": (0.015, (0.0, 0.0, 0.0), (2.375e-6, 0.0, 0.0, 2.375e-6, 0.0, 7.5e-7)),
    "panda_rightfinger": (0.015, (0.0, 0.0, 0.0), (2.375e-6, 0.0, 0.0, 2.375e-6, 0.0, 7.5e-7)),
}


PANDA_NOTICE = """\
Franka Emika Panda model shipped with touchloc
==============================================

Source: pybullet_data's franka_panda/ (panda.urdf and meshes/), as installed by
the pybullet 3.2.7 wheel, itself derived from Franka Emika's franka_ros
description. Licensed under the Apache License 2.0: see LICENSE.txt (copied
unchanged from pybullet_data's franka_panda/LICENSE.txt).

Changes made by touchloc (all by touchloc.meshes.generate, regenerate with
`python -m touchloc.meshes.generate panda`):

- Kinematics kept exactly: every joint origin, axis and limit of the original
  panda.urdf is unchanged, except that panda_finger_joint1/2 are now `fixed`
  (their axis, limit and mimic elements removed, fingers closed at q = 0), so
  PyBullet sees exactly the 7 arm joints.
- Inertial parameters replaced. The original file carries placeholder inertias
  (0.1 kg m^2 on every axis). panda_link1..panda_link7 now carry the identified
  masses, centres of mass and inertia tensors of C. Gaz, M. Cognetti, A. Oliva,
  P. Robuffo Giordano, A. De Luca, "Dynamic Identification of the Franka Emika
  Panda Robot With Retrieval of Feasible Parameters Using Penalty-Based
  Optimization", IEEE RA-L 4(4), 2019, in the form published with Franka's
  franka_description. panda_link0, panda_hand and the fingers (not identified
  in that paper) carry franka_description's values. Note that the identified
  link1 inertia (ixx, iyy about 0.70 kg m^2) is much larger than the link's
  geometry suggests; it is kept as published: link1 only ever rotates about z,
  where its value (izz = 0.0091) is the one that matters.
- Visual meshes (meshes/visual/*.obj in the original) rewritten as one object
  per file with merged vertices (the originals hold V ~ 3F duplicated
  vertices), no materials or textures, 1 um coordinate resolution. Where
  welding the colour patches, splitting T-junctions and fan-filling the
  remaining holes gives a watertight mesh (link4) that repair is kept; the
  other multi-patch meshes (link3, link5, link6, hand) are shipped merged but
  not watertight. panda_link0 and panda_link7 have no visual mesh in the
  original and use its collision mesh; so do we (visual/link0.obj,
  visual/link7.obj are merged copies of meshes/collision/link0.obj, link7.obj).
- Collision meshes replaced by a convex decomposition of each visual mesh
  (pybullet.vhacd, then each piece re-hulled), one OBJ object per convex
  piece, so simulated contacts happen near the curved surface rather than on a
  single coarse hull.
- Mesh paths are relative to panda.urdf (no package:// URIs).
"""


def pybullet_panda_dir() -> Path:
    """pybullet_data's ``franka_panda`` directory (the source of our copy)."""
    import pybullet_data

    return Path(pybullet_data.getDataPath()) / "franka_panda"


def _edges_with_counts(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Directed edges (3F, 2) of ``faces`` and how many faces share each one."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    _, inv, cnt = np.unique(np.sort(e, axis=1), axis=0, return_inverse=True, return_counts=True)
    return e, cnt[inv.reshape(-1)]


def fix_t_junctions(
    vertices: np.ndarray, faces: np.ndarray, tol: float = 1e-5, rounds: int = 20
) -> np.ndarray:
    """Split faces whose boundary edge has another boundary vertex on it (a T-junction).

    vertices (V, 3) m, faces (F, 3); tol is the distance in m within which a
    vertex counts as lying on an edge. Returns the new faces, same orientation.
    """
    from scipy.spatial import cKDTree

    f = np.asarray(faces)
    for _ in range(rounds):
        e, cnt = _edges_with_counts(f)
        on_boundary = cnt == 1
        if not on_boundary.any():
            break
        be = e[on_boundary]
        bface = np.tile(np.arange(len(f)), 3)[on_boundary]
        bv = np.unique(be)
        tree = cKDTree(vertices[bv])
        splits = {}
        for (a, b), fi in zip(be, bface, strict=True):
            if fi in splits:
                continue
            pa, d = vertices[a], vertices[b] - vertices[a]
            length = float(np.linalg.norm(d))
            cand = bv[tree.query_ball_point(pa + 0.5 * d, 0.5 * length + tol)]
            cand = cand[(cand != a) & (cand != b)]
            if len(cand) == 0:
                continue
            t = (vertices[cand] - pa) @ d / (length * length)
            dist = np.linalg.norm(vertices[cand] - (pa + t[:, None] * d), axis=1)
            ok = (t > 1e-6) & (t < 1 - 1e-6) & (dist < tol)
            if ok.any():
                splits[int(fi)] = (a, b, cand[ok][np.argsort(t[ok])])
        if not splits:
            break
        keep = np.ones(len(f), dtype=bool)
        new = []
        for fi in sorted(splits):
            a, b, pts = splits[fi]
            c = next(x for x in f[fi] if x != a and x != b)
            chain = [a, *pts.tolist(), b]
            new += [[chain[i], chain[i + 1], c] for i in range(len(chain) - 1)]
            keep[fi] = False
        f = np.vstack([f[keep], np.asarray(new, dtype=f.dtype)])
    return f


def fill_holes_fan(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Close every boundary loop with a fan around its centroid. Returns (V', F')."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    e, cnt = _edges_with_counts(faces)
    be = e[cnt == 1]
    if len(be) == 0:
        return vertices, faces
    n = len(vertices)
    graph = coo_matrix((np.ones(len(be)), (be[:, 0], be[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    loops, comp = np.unique(label[be[:, 0]], return_inverse=True)
    centroids = np.array([vertices[np.unique(be[comp == k])].mean(axis=0)
                          for k in range(len(loops))])
    fan = np.column_stack([be[:, 1], be[:, 0], n + comp])
    return np.vstack([vertices, centroids]), np.vstack([faces, fan])


def panda_surface(path: Path) -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """One pybullet_data Panda OBJ as (surface, closed proxy), vertices merged.

    The visual OBJs are several colour patches whose shared borders were not
    welded. After merging, T-junctions are split and holes fan-filled; the
    surface we ship keeps that repair only where it makes the mesh watertight,
    while the proxy (given to V-HACD, whose voxelizer needs a closed surface to
    fill the interior) always has it.
    """
    raw = trimesh.load(str(path), force="mesh", process=False)
    merged = quantize_mesh(trimesh.Trimesh(raw.vertices, raw.faces, process=False))
    if merged.is_watertight:
        return merged, merged
    v = np.asarray(merged.vertices)
    f = fix_t_junctions(v, np.asarray(merged.faces))
    v, f = fill_holes_fan(v, f)
    repaired = quantize_mesh(trimesh.Trimesh(v, f, process=False))
    return (repaired if repaired.is_watertight else merged), repaired


def _quiet_vhacd(src: Path, dst: Path, log: Path) -> None:
    """Run pybullet.vhacd with its C-level chatter on stdout sent to the log."""
    import os
    import sys

    import pybullet

    sys.stdout.flush()
    saved = os.dup(1)
    with open(log, "ab") as sink:
        os.dup2(sink.fileno(), 1)
        try:
            pybullet.vhacd(str(src), str(dst), str(log), **VHACD_PARAMS)
        finally:
            os.dup2(saved, 1)
            os.close(saved)


def convex_decomposition(mesh: trimesh.Trimesh) -> list[trimesh.Trimesh]:
    """Convex pieces of ``mesh`` from pybullet's V-HACD, each re-hulled by qhull.

    Re-hulling the rounded piece vertices makes the pieces exactly convex and
    their bytes independent of vhacd's own output formatting.
    """
    with tempfile.TemporaryDirectory() as tmp:
        src, dst, log = Path(tmp) / "in.obj", Path(tmp) / "out.obj", Path(tmp) / "log.txt"
        write_obj(src, [mesh], ["surface"])
        _quiet_vhacd(src, dst, log)
        parts = load_obj_parts(dst)
    pieces = [trimesh.convex.convex_hull(np.round(p.vertices, OBJ_DECIMALS)) for p in parts]
    pieces = [p for p in pieces if p.volume > 1e-9]
    # order pieces by centroid so the file does not depend on vhacd's ordering
    pieces.sort(key=lambda p: tuple(np.round(p.center_mass, 4)))
    return pieces


def load_obj_parts(path: Path | str) -> list[trimesh.Trimesh]:
    """The ``o`` objects of an OBJ file as separate meshes (v/f lines only)."""
    verts, parts, current = [], [], None
    for line in Path(path).read_text().splitlines():
        if line.startswith("v "):
            verts.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("o ") or current is None and line.startswith("f "):
            current = []
            parts.append(current)
        if line.startswith("f "):
            current.append([int(tok.split("/")[0]) - 1 for tok in line.split()[1:4]])
    v = np.asarray(verts, dtype=np.float64)
    out = []
    for faces in parts:
        if not faces:
            continue
        f = np.asarray(faces)
        used, inv = np.unique(f, return_inverse=True)
        out.append(trimesh.Trimesh(v[used], inv.reshape(f.shape), process=False))
    return out


def _inertial_element(mass: float, com: Sequence[float], inertia: Sequence[float]) -> ET.Element:
    el = ET.Element("inertial")
    ET.SubElement(el, "origin", rpy="0 0 0", xyz=fmt_vec(com, 7))
    ET.SubElement(el, "mass", value=fmt(mass, 7))
    keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    ET.SubElement(el, "inertia", {k: fmt(x, 7) for k, x in zip(keys, inertia, strict=True)})
    return el


def generate_panda(out: Path) -> list[Path]:
    """Write ``panda/panda.urdf``, its meshes, LICENSE.txt and NOTICE.txt under ``out``."""
    src = pybullet_panda_dir()
    d = out / "panda"
    written = []
    for name in PANDA_LINKS:
        kind = "collision" if name in ("link0", "link7") else "visual"
        surface, proxy = panda_surface(src / "meshes" / kind / f"{name}.obj")
        vis = d / "visual" / f"{name}.obj"
        write_obj(vis, [surface], [name],
                  header=f"Franka Panda {name}: pybullet_data meshes/{kind}/{name}.obj, "
                  "vertices merged (Apache-2.0, see ../NOTICE.txt)")
        pieces = convex_decomposition(proxy)
        col = d / "collision" / f"{name}.obj"
        write_obj(col, pieces, [f"{name}_hull{i}" for i in range(len(pieces))],
                  header=f"Franka Panda {name}: V-HACD convex pieces of visual/{name}.obj")
        written += [vis, col]

    tree = ET.parse(src / "panda.urdf")
    robot = tree.getroot()
    for link in robot.iter("link"):
        lname = link.get("name")
        if lname in PANDA_INERTIALS:
            old = link.find("inertial")
            idx = list(link).index(old)
            link.remove(old)
            link.insert(idx, _inertial_element(*PANDA_INERTIALS[lname]))
        for tag in ("visual", "collision"):
            for el in link.iter(tag):
                mesh = el.find("geometry/mesh")
                if mesh is None:
                    continue
                stem = Path(mesh.get("filename")).stem
                mesh.set("filename", f"{tag}/{stem}.obj")
    for joint in robot.iter("joint"):
        if joint.get("name") in ("panda_finger_joint1", "panda_finger_joint2"):
            # fixed fingers: PyBullet then has exactly the 7 arm DoF (docs/DESIGN.md §4.6)
            joint.set("type", "fixed")
            for tag in ("axis", "limit", "mimic"):
                for el in joint.findall(tag):
                    joint.remove(el)
    ET.indent(tree, space="  ")
    text = ET.tostring(robot, encoding="unicode")
    urdf = d / "panda.urdf"
    urdf.write_text(
        '<?xml version="1.0"?>\n'
        "<!-- Franka Panda from pybullet_data (Apache-2.0), modified by touchloc: see "
        "NOTICE.txt. Generated by touchloc.meshes.generate; do not edit. -->\n" + text + "\n"
    )
    shutil.copyfile(src / "LICENSE.txt", d / "LICENSE.txt")
    (d / "NOTICE.txt").write_text(PANDA_NOTICE)
    return [urdf, d / "LICENSE.txt", d / "NOTICE.txt", *written]


def main(argv: Sequence[str] | None = None) -> None:
    """Command line entry: regenerate the chosen robots' files."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    choices = ["planar", "curved", "panda", "all"]
    parser.add_argument("robot", nargs="?", default="all", choices=choices)
    parser.add_argument("--out", type=Path, default=HERE, help="output root (default: the package)")
    args = parser.parse_args(argv)
    gens = {"planar": generate_planar, "curved": generate_curved, "panda": generate_panda}
    for name, gen in gens.items():
        if args.robot in (name, "all"):
            for p in gen(args.out):
                print(p)


if __name__ == "__main__":
    main()
