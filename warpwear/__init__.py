"""warpwear: wear and creep of the polyethylene inlay of a knee implant.

Units everywhere at the public interface: mm, N, MPa, s, deg (torques in N m).

>>> from warpwear import Config, run_contact
>>> result = run_contact(Config.default())          # doctest: +SKIP
"""

import os as _os

# From a source checkout (`python -m pytest` in the repository puts the checkout ahead of the installed
# package) the kernels live in the top-level kernels/ folder rather than in warpwear/kernels: let the
# package find them there. An installed warpwear has warpwear/kernels and does not need this.
if not _os.path.isdir(_os.path.join(_os.path.dirname(__file__), "kernels")):
    _root = _os.path.dirname(_os.path.dirname(_os.path.abspath(__file__)))
    if _os.path.isfile(_os.path.join(_root, "kernels", "__init__.py")):
        __path__.append(_root)  # noqa: F821 (the package's own __path__)

from .config import Config, load_config  # noqa: E402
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
