"""Contact localization from joint torques: models, hypothesis solver, detection.

Public interface (DESIGN §5)::

    model = RobotModel.from_urdf(path, surface="collision")
    loc = Localizer(model, friction=0.5, noise_std=0.05)
    est = loc.localize(q, tau)
"""

from touchloc.localize.contact import ContactModel
from touchloc.localize.estimate import Estimate, Hypothesis, Region
from touchloc.localize.localizer import Localizer
from touchloc.localize.model import Body, RobotModel, with_edge_faces

__all__ = ["Body", "ContactModel", "Estimate", "Hypothesis", "Localizer", "Region", "RobotModel",
           "with_edge_faces"]
