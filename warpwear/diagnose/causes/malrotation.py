"""The inlay is rotated about the tibial axis on the tray (internal-external malrotation).
Extension: the inlay rotated by the fitted angle [deg] about the tibial axis."""

from . import Cause, Parameter


class Malrotation(Cause):
    name = "malrotation"
    title = "the inlay is rotated internally or externally"
    extension = "rotate the inlay about the tibial axis by the fitted angle"
    sees = ("kinematics", "deviation map")
    parameters = (Parameter("ie_deg", "deg", 0.0, -10.0, 10.0, 1.0, (2.0, 5.0)),)

    def theta(self, theta, x):
        th = {k: dict(v) for k, v in theta.items()}
        th["position"]["ie_deg"] = theta["position"]["ie_deg"] + x[0]
        return th


CAUSE = Malrotation()
