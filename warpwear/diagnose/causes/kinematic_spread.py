"""The bench's motion changed over the test (drift of the AP and IE amplitudes between intervals).

Extension: the model driven in displacement control along its AP and IE trajectories, with amplitudes
that change linearly over the test at the fitted rates [fraction per million cycles], centred on the
middle of the test (the test-average motion is the model's). Needs the bundle's per-interval cycles."""

import numpy as np

from . import Cause, Parameter


class KinematicSpread(Cause):
    name = "kinematic-spread"
    title = "the bench's AP and IE amplitudes drifted over the test"
    extension = "drive AP and IE along the model's trajectories with amplitudes drifting at the fitted rates"
    drive = "bench"
    sees = ("kinematics (per interval)",)
    parameters = (
        Parameter("ap_drift_per_Mc", "1/Mc", 0.0, -0.2, 0.2, 0.03, (0.04, 0.1)),
        Parameter("ie_drift_per_Mc", "1/Mc", 0.0, -0.2, 0.2, 0.03, (0.04, 0.1)),
    )

    def interval_factors(self, x, tau_Mc):
        import jax.numpy as jnp

        tau = jnp.asarray(np.asarray(tau_Mc, float))
        return jnp.stack([1.0 + x[0] * tau, 1.0 + x[1] * tau], -1)

    def applicable(self, bundle):
        if len(bundle.kinematics_intervals) < 3:
            return "needs the kinematics of at least three measurement intervals (kinematics_intervals)"
        return None


CAUSE = KinematicSpread()
