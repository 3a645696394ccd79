"""Bad input gets a clear error naming the problem, never a wrong answer."""

from __future__ import annotations

import numpy as np
import pytest

from touchloc.localize import Localizer, RobotModel
from touchloc.localize.detect import detect

ARM = """<robot name="r"><link name="base"/>
<link name="l1">{geom}</link>
<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
<limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"""


def _urdf(tmp_path, geom: str):
    path = tmp_path / "r.urdf"
    path.write_text(ARM.format(geom=geom))
    return path


def test_wrong_length_and_nonfinite_vectors(planar_model):
    loc = Localizer(planar_model, strategy="brute-force")
    with pytest.raises(ValueError, match="q must have length 3"):
        loc.localize(np.zeros(2), np.zeros(3))
    with pytest.raises(ValueError, match="tau must have length 3"):
        loc.localize(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError, match=r"tau has non-finite entries at indices \[1\]"):
        loc.localize(np.zeros(3), np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match="q has non-finite"):
        loc.localize(np.array([0.0, np.inf, 0.0]), np.zeros(3))
    with pytest.raises(ValueError, match="1-D"):
        loc.localize(np.zeros((3, 1)), np.zeros(3))


def test_unknown_options(planar_model):
    with pytest.raises(ValueError, match="surface must be one of"):
        RobotModel.from_urdf("whatever.urdf", surface="skin")
    with pytest.raises(ValueError, match="strategy must be one of"):
        Localizer(planar_model, strategy="guess")
    with pytest.raises(ValueError, match="noise_std"):
        Localizer(planar_model, noise_std=-1.0)
    with pytest.raises(ValueError, match="unknown or static link 'nope'"):
        planar_model.body_index("nope")


def test_missing_urdf_and_missing_mesh(tmp_path):
    with pytest.raises(FileNotFoundError, match="URDF not found"):
        RobotModel.from_urdf(tmp_path / "absent.urdf")
    gone = '<collision><geometry><mesh filename="gone.obj"/></geometry></collision>'
    path = _urdf(tmp_path, gone)
    with pytest.raises(FileNotFoundError, match="gone.obj"):
        RobotModel.from_urdf(path)


def test_broken_mesh_file(tmp_path):
    (tmp_path / "bad.obj").write_text("this is not an obj file\nv 1 2\n")
    path = _urdf(tmp_path, '<collision><geometry><mesh filename="bad.obj"/></geometry></collision>')
    with pytest.raises(ValueError, match="bad.obj"):
        RobotModel.from_urdf(path)


def test_urdf_without_meshes(tmp_path):
    path = _urdf(tmp_path, "")
    with pytest.raises(ValueError, match="no collision meshes on links moved by its joints"):
        RobotModel.from_urdf(path)


def test_malformed_urdf(tmp_path):
    path = tmp_path / "m.urdf"
    path.write_text("<robot><link name='a'>")
    with pytest.raises(ValueError, match="cannot parse URDF"):
        RobotModel.from_urdf(path)


def test_primitives_and_degenerate_faces_are_handled(tmp_path):
    (tmp_path / "deg.obj").write_text(
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 2 0 0\nf 1 2 3\nf 1 2 4\n"  # second face has zero area
    )
    path = _urdf(tmp_path, '<collision><geometry><mesh filename="deg.obj"/></geometry></collision>'
                 '<collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision>')
    model = RobotModel.from_urdf(path)
    rep = model.bodies[0].reports[0]
    assert rep.dropped_degenerate == 1
    assert model.bodies[0].n_faces == 1 + 12


def test_detect_rejects_bad_noise_and_rates():
    with pytest.raises(ValueError, match="false_alarm_rate"):
        detect(np.zeros(3), 0.1, false_alarm_rate=0.0)
    with pytest.raises(ValueError, match="noise_std vector must have 3"):
        detect(np.zeros(3), np.ones(2))
    with pytest.raises(ValueError, match="not positive definite"):
        detect(np.zeros(2), np.array([[1.0, 2.0], [2.0, 1.0]]))
