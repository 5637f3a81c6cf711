"""warpwear: wear and creep of the polyethylene inlay of a knee implant.

Units everywhere at the public interface: mm, N, MPa, s, deg (torques in N m).

>>> from warpwear import Config, run_contact
>>> result = run_contact(Config.default())          # doctest: +SKIP
"""

from .config import Config, load_config
from .contact.model import ContactParams, ElasticFoundation
from .contact.solver import SolverParams
from .contact_run import run_contact
from .errors import (
    ConfigError,
    ContactError,
    ContactLostError,
    ConvergenceError,
    DislocationError,
    MeshError,
    WarpwearError,
    WaveformError,
)
from .geometry.implant import ImplantParams
from .implant import Implant
from .waveforms import Restraints, iso14243_1, iso14243_3, level_walking, read_csv, read_opensim

__version__ = "0.1.0"

__all__ = [
    "Config",
    "load_config",
    "run_contact",
    "Implant",
    "ImplantParams",
    "ContactParams",
    "ElasticFoundation",
    "SolverParams",
    "Restraints",
    "iso14243_1",
    "iso14243_3",
    "level_walking",
    "read_csv",
    "read_opensim",
    "WarpwearError",
    "ConfigError",
    "MeshError",
    "WaveformError",
    "ContactError",
    "ContactLostError",
    "DislocationError",
    "ConvergenceError",
]
