"""Contact localization from joint torques: models, hypothesis solver, detection.

Public interface (DESIGN §5)::

    model = RobotModel.from_urdf(path, surface="collision")
    loc = Localizer(model, friction=0.5, noise_std=0.05)
    c = sample_contact(model, np.random.default_rng(0))  # q, tau and the truth
    est = loc.localize(c.q, c.tau)
"""

from touchloc.localize.contact import ContactModel
from touchloc.localize.estimate import Estimate, Hypothesis, NotDetected, Region
from touchloc.localize.localizer import Localizer
from touchloc.localize.model import Body, RobotModel, with_edge_faces
from touchloc.localize.sample import Contact, sample_contact

__all__ = ["Body", "Contact", "ContactModel", "Estimate", "Hypothesis", "Localizer", "NotDetected",
           "Region", "RobotModel", "sample_contact", "with_edge_faces"]
