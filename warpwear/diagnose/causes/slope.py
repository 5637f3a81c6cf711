"""The inlay is mounted with a posterior slope other than the nominal one.
Extension: the inlay tilted by the fitted extra posterior slope [deg] about the ML axis."""

from . import Cause, Parameter


class Slope(Cause):
    name = "slope"
    title = "the posterior slope differs from nominal"
    extension = "tilt the inlay by the fitted extra posterior slope"
    sees = ("kinematics", "deviation map")
    parameters = (Parameter("slope_deg", "deg", 0.0, -8.0, 8.0, 1.0, (2.0, 5.0)),)

    def theta(self, theta, x):
        th = {k: dict(v) for k, v in theta.items()}
        th["position"]["slope_deg"] = theta["position"]["slope_deg"] + x[0]
        return th


CAUSE = Slope()
