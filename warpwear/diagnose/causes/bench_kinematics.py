"""The bench moved differently from the force-controlled model (the reference paper's finding).

Extension: the model driven in displacement control along its own force-controlled AP and IE
trajectories, each scaled about zero by a factor fitted to the measured traces (a factor below 1: the
simulator's dynamics, friction and fixture compliance move the tibia less than the model's free
equilibrium does). Units: factors are dimensionless."""

from . import Cause, Parameter


class BenchKinematics(Cause):
    name = "bench-kinematics"
    title = "the bench's AP and IE motion differs from the force-controlled model's"
    extension = "drive AP and IE in displacement control: the model's trajectories scaled by the fitted factors"
    drive = "bench"
    sees = ("kinematics", "gravimetry", "deviation map")
    parameters = (
        Parameter("ap_factor", "", 1.0, 0.05, 2.0, 0.2, (0.2, 0.6)),
        Parameter("ie_factor", "", 1.0, 0.05, 2.0, 0.2, (0.2, 0.6)),
    )

    def theta(self, theta, x):
        th = {k: dict(v) for k, v in theta.items()}
        th["scale"]["ap"] = theta["scale"]["ap"] * x[0]
        th["scale"]["ie"] = theta["scale"]["ie"] * x[1]
        return th


CAUSE = BenchKinematics()
