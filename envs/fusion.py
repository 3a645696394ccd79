"""The fused estimate of the current contact, at control rate (the recovery envs' ``fusion``).

While the detector fires, every control step adds its (q, τ̂) to the localizer's fusion
(:meth:`~touchloc.localize.Localizer.update`: the certified optimum over every sample of the
contact kept so far); the contact has ended once the detector has been quiet for
:data:`QUIET_STEPS` control steps in a row, and the next detection starts a new fusion
(:meth:`~touchloc.localize.Localizer.reset`). A new contact sooner than that is for the
localizer's own restart test (``est.stats["restarted"]``) to catch.

The env (``RecoveryEnv(fusion=True)``) and a controller that localizes τ̂ itself
(``retreat_localized``'s ``hedge``) follow the same rule through :class:`ContactFusion`.
"""

from __future__ import annotations

import numpy as np

from touchloc.localize import Localizer
from touchloc.localize.estimate import Estimate

#: control steps (20 ms each) the detector must stay quiet before a contact counts as ended:
#: a pressed contact whose τ̂ dips under the threshold for a step or two (the force falls as
#: the arm backs off) keeps its samples; a re-contact after a retreat (in the v1 envs, tens of
#: steps later) starts afresh
QUIET_STEPS = 5


class ContactFusion:
    """The fused estimate of the current contact from ``localizer`` (its fusion state is
    this object's: call nothing else on it that updates or resets).

    :param localizer: the Localizer whose ``update``/``reset`` hold the fusion.
    :param quiet_steps: control steps without a detection that end a contact.
    """

    def __init__(self, localizer: Localizer, quiet_steps: int = QUIET_STEPS) -> None:
        if int(quiet_steps) < 1:
            raise ValueError(f"quiet_steps must be >= 1, got {quiet_steps}")
        self.localizer = localizer
        self.quiet_steps = int(quiet_steps)
        self.quiet = 0  # control steps since the detector last fired
        self.reset()

    def reset(self) -> None:
        """Forget the current contact (a new episode)."""
        self.localizer.reset()
        self.quiet = self.quiet_steps  # the next detection starts a new contact

    def step(self, q: np.ndarray, tau: np.ndarray, detected: bool) -> Estimate | None:
        """One control step at ``q`` (n,) rad with τ̂ ``tau`` (n,) N·m: while ``detected``,
        the fused estimate of the current contact (``update``: not localized when the
        localizer's own test does not fire, as ``localize``), else None; the contact ends
        after ``quiet_steps`` quiet steps."""
        if not detected:
            self.quiet += 1
            if self.quiet == self.quiet_steps:
                self.localizer.reset()
            return None
        self.quiet = 0
        return self.localizer.update(q, tau)
