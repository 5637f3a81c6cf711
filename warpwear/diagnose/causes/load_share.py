"""The axial load is shared between the condyles differently (the line of the axial force lies more
medially or laterally than commanded: fixture alignment, varus-valgus setting). Extension: the line of
the axial force shifted by the fitted distance [mm], medial positive."""

from . import Cause, Parameter


class LoadShare(Cause):
    name = "load-share"
    title = "the medial-lateral share of the axial load differs"
    extension = "shift the line of the axial force medially by the fitted distance"
    sees = ("deviation map",)
    parameters = (Parameter("load_ml_mm", "mm", 0.0, -10.0, 10.0, 2.0, (4.0, 8.0)),)

    def theta(self, theta, x):
        th = {k: dict(v) for k, v in theta.items()}
        th["position"]["load_ml_mm"] = theta["position"]["load_ml_mm"] + x[0]
        return th


CAUSE = LoadShare()
