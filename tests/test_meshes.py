"""Behaviour of the shipped meshes and URDFs (touchloc.meshes)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pybullet as p
import pytest
import trimesh
import yourdfpy

from touchloc.meshes import ROBOTS, urdf_path
from touchloc.meshes import generate as gen

MOVABLE = {"planar": 3, "curved": 7, "panda": 7}
# Multi-patch pybullet_data visual meshes that no automatic repair closes (NOTICE.txt);
# everything else we ship as a visual surface must be watertight.
KNOWN_OPEN = {"panda": {"link3", "link5", "link6", "hand"}}


@pytest.fixture
def client():
    cid = p.connect(p.DIRECT)
    yield cid
    p.disconnect(cid)


def _mesh_refs(robot: str) -> list[tuple[str, str, Path]]:
    """(link, 'visual'|'collision', absolute mesh path) for every mesh in the URDF."""
    urdf = urdf_path(robot)
    out = []
    for link in ET.parse(urdf).getroot().iter("link"):
        for tag in ("visual", "collision"):
            for el in link.iter(tag):
                mesh = el.find("geometry/mesh")
                if mesh is not None:
                    fn = mesh.get("filename")
                    assert "://" not in fn, fn
                    out.append((link.get("name"), tag, urdf.parent / fn))
    return out


@pytest.mark.parametrize("robot", sorted(ROBOTS))
def test_loads_in_pybullet_with_movable_joints(robot, client, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # relative mesh paths must not depend on the cwd
    body = p.loadURDF(str(urdf_path(robot)), useFixedBase=True, physicsClientId=client)
    n = p.getNumJoints(body, physicsClientId=client)
    types = [p.getJointInfo(body, i, physicsClientId=client)[2] for i in range(n)]
    assert sum(t != p.JOINT_FIXED for t in types) == MOVABLE[robot]
    for i in range(-1, n):
        mass = p.getDynamicsInfo(body, i, physicsClientId=client)[0]
        assert mass >= 0.0


@pytest.mark.parametrize("robot", sorted(ROBOTS))
def test_loads_in_yourdfpy(robot, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    urdf = yourdfpy.URDF.load(str(urdf_path(robot)), build_scene_graph=False, load_meshes=False)
    assert len(urdf.actuated_joint_names) == MOVABLE[robot]


@pytest.mark.parametrize("robot", sorted(ROBOTS))
def test_meshes_exist_load_and_visuals_are_closed(robot):
    refs = _mesh_refs(robot)
    assert refs
    for link, tag, path in refs:
        assert path.is_file(), path
        mesh = trimesh.load(str(path), force="mesh")
        assert len(mesh.faces) > 0
        assert len(mesh.vertices) < 1.5 * len(mesh.faces)  # merged, not V ~ 3F
        if tag == "visual":
            short = link.removeprefix("panda_").replace("leftfinger", "finger")
            if short not in KNOWN_OPEN.get(robot, set()) and "rightfinger" not in short:
                assert mesh.is_watertight, path
                assert mesh.is_winding_consistent, path
            assert mesh.volume > 0, path


@pytest.mark.parametrize("robot", sorted(ROBOTS))
def test_inertials_physical(robot):
    urdf = yourdfpy.URDF.load(str(urdf_path(robot)), build_scene_graph=False, load_meshes=False)
    moving = 0
    for link in urdf.robot.links:
        if link.inertial is None:
            continue
        m, inertia = link.inertial.mass, np.asarray(link.inertial.inertia)
        if m == 0.0:
            continue
        assert m > 0
        moving += 1
        eig = np.linalg.eigvalsh(inertia)
        assert eig.min() > 0, link.name
        d = np.diag(inertia)
        tol = 1e-9
        assert d[0] + d[1] >= d[2] - tol and d[1] + d[2] >= d[0] - tol and d[0] + d[2] >= d[1] - tol
    assert moving >= MOVABLE[robot]


def test_curved_arm_mass_and_faces():
    urdf = yourdfpy.URDF.load(str(urdf_path("curved")), build_scene_graph=False, load_meshes=False)
    total = sum(link.inertial.mass for link in urdf.robot.links)
    assert 15.0 <= total <= 20.0
    for link, tag, path in _mesh_refs("curved"):
        if tag == "visual" and link != "link0":
            assert 2000 <= len(trimesh.load(str(path), force="mesh").faces) <= 6000


def test_planar_features_on_surface_with_outward_normals():
    feats = gen.planar_features()
    assert [f["index"] for f in feats] == [1, 2, 3, 4, 5, 6]
    root = urdf_path("planar").parent
    eps = 1e-3
    for f in feats:
        mesh = trimesh.load(str(root / f"{f['link']}.obj"), force="mesh")
        n = f["normal"]
        assert np.isclose(np.linalg.norm(n), 1.0) and n[2] == 0.0
        assert np.isclose(np.dot(n, f["end"] - f["start"]), 0.0)
        pts = np.array([f["start"], f["end"], 0.5 * (f["start"] + f["end"])])
        _, dist, _ = trimesh.proximity.closest_point(mesh, pts)
        assert np.all(dist < 1e-9)
        mid = pts[2]
        assert not mesh.contains([mid + eps * n])[0]
        assert mesh.contains([mid - eps * n])[0]


def test_planar_joint_frames_at_zero(client):
    body = p.loadURDF(str(urdf_path("planar")), useFixedBase=True, physicsClientId=client)
    pos = [
        np.array(p.getLinkState(body, i, computeForwardKinematics=True, physicsClientId=client)[4])
        for i in range(3)
    ]
    np.testing.assert_allclose(pos[0], [0, 0, 0], atol=1e-6)
    np.testing.assert_allclose(pos[1], [1, 0, 0], atol=1e-6)
    np.testing.assert_allclose(pos[2], [2, 0, 0], atol=1e-6)


def test_planar_generator_is_deterministic(tmp_path):
    gen.generate_planar(tmp_path)
    shipped = urdf_path("planar").parent
    made = sorted((tmp_path / "planar").iterdir())
    assert {q.name for q in made} == {"planar_arm.urdf", "link1.obj", "link2.obj", "link3.obj"}
    for q in made:
        assert q.read_bytes() == (shipped / q.name).read_bytes(), q.name


def test_curved_generator_is_deterministic(tmp_path):
    gen.generate_curved(tmp_path)
    shipped = urdf_path("curved").parent
    for q in sorted((tmp_path / "curved").rglob("*.*")):
        assert q.read_bytes() == (shipped / q.relative_to(tmp_path / "curved")).read_bytes()


def _probe_distance(client, body, link, point):
    sphere = p.createCollisionShape(p.GEOM_SPHERE, radius=0.002, physicsClientId=client)
    probe = p.createMultiBody(0, sphere, basePosition=point, physicsClientId=client)
    cps = p.getClosestPoints(body, probe, 0.3, linkIndexA=link, physicsClientId=client)
    p.removeBody(probe, physicsClientId=client)
    return min(c[8] for c in cps)


def test_curved_collision_is_a_compound_following_the_concave_side(client):
    body = p.loadURDF(str(urdf_path("curved")), useFixedBase=True, physicsClientId=client)
    # link2 (index 1) is an elbow bulging to +x: the inner side of the bend is
    # concave, so a point there lies inside the link's single convex hull but
    # outside the tube. A compound of convex pieces reports it outside.
    parts = gen.load_obj_parts(urdf_path("curved").parent / "collision" / "link2.obj")
    assert len(parts) >= 4
    visual = trimesh.load(str(urdf_path("curved").parent / "visual" / "link2.obj"), force="mesh")
    hull = visual.convex_hull
    z2 = p.getLinkState(body, 1, computeForwardKinematics=True, physicsClientId=client)[4][2]
    mid = np.array([-0.03, 0.0, 0.5 * gen.CURVED_JOINT_OFFSETS[2]])
    assert hull.contains([mid])[0] and not visual.contains([mid])[0]
    gap = -trimesh.proximity.signed_distance(visual, [mid])[0]
    d = _probe_distance(client, body, 1, [mid[0], mid[1], z2 + mid[2]])
    assert d > 0.5 * gap


def test_panda_keeps_original_kinematics():
    ours = ET.parse(urdf_path("panda")).getroot()
    orig = ET.parse(gen.pybullet_panda_dir() / "panda.urdf").getroot()
    mine = {j.get("name"): j for j in ours.iter("joint")}
    for j in orig.iter("joint"):
        k = mine[j.get("name")]
        for tag in ("parent", "child"):
            assert k.find(tag).get("link") == j.find(tag).get("link")
        o1, o2 = j.find("origin"), k.find("origin")
        for attr in ("xyz", "rpy"):
            np.testing.assert_array_equal(
                np.fromstring(o1.get(attr, "0 0 0"), sep=" "),
                np.fromstring(o2.get(attr, "0 0 0"), sep=" "),
            )
        if j.get("name").startswith("panda_finger"):
            assert k.get("type") == "fixed"
            continue
        assert k.get("type") == j.get("type")
        if j.find("axis") is not None and j.get("type") != "fixed":
            assert k.find("axis").get("xyz") == j.find("axis").get("xyz")
        if j.find("limit") is not None:
            assert k.find("limit").attrib == j.find("limit").attrib


def test_panda_uses_identified_inertials():
    urdf = yourdfpy.URDF.load(str(urdf_path("panda")), build_scene_graph=False, load_meshes=False)
    masses = {link.name: link.inertial.mass for link in urdf.robot.links if link.inertial}
    assert masses["panda_link1"] == pytest.approx(4.970684)
    assert masses["panda_link7"] == pytest.approx(0.735522)
    root = urdf_path("panda").parent
    assert (root / "LICENSE.txt").read_text().startswith(
        (gen.pybullet_panda_dir() / "LICENSE.txt").read_text()[:200]
    )
    assert "Gaz" in (root / "NOTICE.txt").read_text()


def test_panda_collision_pieces_hug_the_surface():
    root = urdf_path("panda").parent
    for name in ("link1", "link4"):
        visual = trimesh.load(str(root / "visual" / f"{name}.obj"), force="mesh")
        parts = gen.load_obj_parts(root / "collision" / f"{name}.obj")
        assert all(part.is_convex for part in parts)
        hull_volume = sum(part.volume for part in parts)
        # pieces cover the link and add less than its single convex hull would
        assert 0.9 * visual.volume < hull_volume < visual.convex_hull.volume
