"""The soak controls take up fluid at a different rate than the wear specimens, so the fluid-uptake
correction biases the gravimetric wear rate (the scans do not see it). Extension: a constant bias on
every gravimetric wear rate [mm^3 per million cycles] (positive: the wear specimens took up less fluid
than the soak controls, so the corrected loss reads high)."""

from . import Cause, Parameter


class FluidUptake(Cause):
    name = "fluid-uptake"
    title = "the soak controls' fluid uptake biases the gravimetry"
    extension = "add the fitted bias to the gravimetric wear rate"
    sees = ("gravimetry",)
    parameters = (Parameter("bias_mm3_per_Mc", "mm^3/Mc", 0.0, -20.0, 20.0, 0.5, (2.0, 4.0)),)

    def gravimetry_bias_mm3_per_Mc(self, x):
        return x[0]


CAUSE = FluidUptake()
