"""The material wears at a different rate than the wear law's coefficients say (another resin,
sterilisation, cross-linking or lubricant). Extension: the wear factor times the fitted scale."""

from . import Cause, Parameter


class WearFactor(Cause):
    name = "wear-factor"
    title = "the material's wear factor differs from the wear law's"
    extension = "multiply the wear factor k by the fitted scale"
    sees = ("gravimetry", "deviation map")
    parameters = (Parameter("wear_scale", "", 1.0, 0.05, 10.0, 0.3, (0.35, 0.7)),)

    def theta(self, theta, x):
        th = {k: dict(v) for k, v in theta.items()}
        th["model"]["wear_scale"] = theta["model"]["wear_scale"] * x[0]
        return th


CAUSE = WearFactor()
