"""The bench moved as measured: the model driven with the bundle's measured motion instead of the
commanded force control (the reference paper's ISO_DC,mod,meas: driven by the simulator's measured
kinematics, its wear rate fell from 4.8 to 1.6 mm^3/Mc).

Extension: flexion, axial force, AP and IE of the bundle's measured mean cycle drive the model with AP
and IE in displacement control over the whole test. Each trace is smoothed as its departure from the
drive's own (the commanded flexion and axial force, the nominal model's AP and IE): the departure cut
after its first :data:`HARMONICS` Fourier harmonics, added back to the drive's trace. Cutting the trace
itself would ring at the steps of the ISO 14243-1 force profile (by +-100 N at 12 harmonics, down to a
negative axial force at 98 % of the cycle: the femur lifted off on a noise-only bundle). Nothing is
fitted; but the drive takes its AP and IE shapes from the very traces it is compared with, so its BIC
counts their Fourier coefficients as its degrees of freedom (2 x (2 H + 1)): on data the nominal model
explains, copying the noise of the traces does not pass for evidence.
Units: as the bundle's kinematics (mm, deg, N)."""

import numpy as np

from . import Cause

#: Harmonics kept of each measured trace (the drive's shape; the rest is the measurement noise).
HARMONICS = 12


def smooth(values, harmonics: int = HARMONICS) -> np.ndarray:
    """A periodic trace (K,) with its Fourier series cut after ``harmonics`` harmonics."""
    c = np.fft.rfft(np.asarray(values, float))
    c[harmonics + 1 :] = 0.0
    return np.fft.irfft(c, n=len(values))


def smooth_departure(values, reference, harmonics: int = HARMONICS) -> np.ndarray:
    """A periodic trace (K,) smoothed as its departure from ``reference`` (K,): ``reference +
    smooth(values - reference)``; the reference's own sharp features are kept, not rung."""
    ref = np.asarray(reference, float)
    return ref + smooth(np.asarray(values, float) - ref, harmonics)


class MeasuredKinematics(Cause):
    name = "measured-kinematics"
    title = "the bench moved as measured, not as the force-controlled model moves"
    extension = (
        f"drive flexion, axial force, AP and IE in displacement control along the measured mean cycle "
        f"(smoothed to {HARMONICS} harmonics)"
    )
    drive = "bench"
    sees = ("kinematics", "gravimetry", "deviation map")
    parameters = ()

    def __init__(self, traces: dict | None = None):
        self.traces = traces

    @property
    def degrees_of_freedom(self) -> int:
        return 2 * (2 * HARMONICS + 1)

    def for_measurements(self, meas, model):
        traces = {
            "flexion_deg": meas.flexion_deg,
            "axial_force_N": meas.axial_force_N,
            "ap": meas.ap_mm,
            "ie": meas.ie_deg,
        }
        model.problem(self.drive)
        own = model.theta0[self.drive]["samples"]
        return MeasuredKinematics({k: smooth_departure(v, own[k]) for k, v in traces.items()})

    def theta(self, theta, x):
        import jax.numpy as jnp

        if self.traces is None:
            raise RuntimeError("measured-kinematics needs the bundle's traces: use for_measurements first")
        th = {k: dict(v) for k, v in theta.items()}
        for k, v in self.traces.items():
            th["samples"][k] = jnp.asarray(v)
        return th


CAUSE = MeasuredKinematics()
