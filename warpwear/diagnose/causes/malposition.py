"""The inlay sits off its nominal place on the tibial tray (an AP and ML offset of the component).
Extension: the inlay translated by the fitted offsets [mm] in the tibial frame."""

from . import Cause, Parameter


class Malposition(Cause):
    name = "malposition"
    title = "the inlay is offset in AP and ML"
    extension = "translate the inlay by the fitted AP and ML offsets"
    sees = ("kinematics", "deviation map")
    parameters = (
        Parameter("ap_mm", "mm", 0.0, -4.0, 4.0, 0.5, (1.0, 2.5)),
        Parameter("ml_mm", "mm", 0.0, -3.0, 3.0, 0.5, (0.5, 1.5)),
    )

    def theta(self, theta, x):
        th = {k: dict(v) for k, v in theta.items()}
        th["position"]["ap_mm"] = theta["position"]["ap_mm"] + x[0]
        th["position"]["ml_mm"] = theta["position"]["ml_mm"] + x[1]
        return th


CAUSE = Malposition()
