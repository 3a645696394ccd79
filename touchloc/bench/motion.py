"""The motion of the streamed contacts of ``touchloc bench mesh --stream`` (its range and its
statement); imports nothing, so that the CLI's ``--help`` states it without loading the bench.
:func:`touchloc.bench.mesh.stream_contact` draws it."""

#: total joint motion (rad, max-abs joint change from the first sample to the last) of a
#: streamed contact: drawn uniformly in this range per trial
STREAM_MOTION = (0.02, 0.1)

#: the streamed contacts' motion model, as the bench states it (module docs and ``--help``)
STREAM_MOTION_DOC = (
    "from the trial's q0 the arm moves in a straight line along a random joint direction "
    "(Gaussian, scaled so that its largest joint component is 1; a joint whose move would "
    "leave its limits moves the other way), its total motion (max-abs joint change from "
    "the first sample to the last) drawn uniformly in --stream-motion (default 0.02-0.1 "
    "rad) and spread evenly over the K samples; the contact point, its face and the force "
    "direction stay fixed in the touched body's frame (the single-shot trial's, inside the "
    "friction cone); the force magnitude is the trial's times 1 + a sin(phi + pi s/(K-1)) "
    "at sample s (a ~ U[0, 0.5], phi ~ U[0, 2 pi]: a smooth factor in [0.5, 1.5]); "
    "tau_s = J_s(p)^T f_s plus fresh Gaussian noise sigma on each sample, each trial's "
    "stream seeded by (seed, sigma, trial), the same for every strategy")
