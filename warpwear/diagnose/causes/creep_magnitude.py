"""Creep of the inlay larger or smaller than the creep law gives (its magnitude, or less recovery before
the scan). Seen by the scans only: gravimetry weighs wear, not creep. Extension: the retained creep
strain times the fitted scale."""

from . import Cause, Parameter


class CreepMagnitude(Cause):
    name = "creep-magnitude"
    title = "creep (or its recovery) differs from the creep law's"
    extension = "multiply the retained creep strain by the fitted scale"
    sees = ("deviation map",)
    # realistic sizes: the default creep law's stress (a confined column, 0.15 p) gives the lower end of
    # the creep; uniaxial stress gives 6.8 times as much (see CreepParams): 3 to 5 times the default
    parameters = (Parameter("creep_scale", "", 1.0, 0.0, 10.0, 0.5, (2.0, 4.0)),)

    def theta(self, theta, x):
        th = {k: dict(v) for k, v in theta.items()}
        th["model"]["creep_scale"] = theta["model"]["creep_scale"] * x[0]
        return th


CAUSE = CreepMagnitude()
