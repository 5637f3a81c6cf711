"""Measured data of a knee-simulator wear test, for ``warpwear diagnose``.

* :mod:`.bundle`: the bundle folder (manifest, kinematics, gravimetry, scans, deviation map): loading,
  validation (:class:`~warpwear.errors.BundleError`) and atomic writing.
* :mod:`.gravimetry`: fluid-uptake-corrected wear volumes and wear rates as ISO 14243-2 and the paper.
* :mod:`.scans`: scan loading, ICP registration and alignment, the axial deviation map.
* :mod:`.causes`: the registry of candidate causes (one file each).
* :mod:`.model`: the nominal model of a test, its re-run with an extension, the fitting surrogate.
* :mod:`.engine`: :func:`diagnose` (compare, fit, rank, extend, measure the gain).
* :mod:`.report`: the Markdown/JSON report; :mod:`.synthetic`: virtual bench tests with a hidden effect;
  :mod:`.trials`: hidden-effect trials (identification rates).

Units: mm, N, s, deg; masses in mg, volumes in mm^3, density in g/cm^3, cycles as plain counts, wear
rates in mm^3 per million cycles (``_per_Mc``).
"""

from .bundle import (
    DEFAULT_KINEMATICS_UNCERTAINTY,
    DEVIATION_COLUMNS,
    GRAVIMETRY_COLUMNS,
    KINEMATICS_COLUMNS,
    KINEMATICS_TO_WAVEFORM,
    MANIFEST_NAME,
    REQUIRED_KINEMATICS_COLUMNS,
    Bundle,
    DeviationMap,
    GravimetryTable,
    MeasuredCycle,
    TestInfo,
    Uncertainty,
    check_scan_matches,
    load_bundle,
    manifest_dict,
    write_bundle,
    write_deviation_csv,
    write_gravimetry_csv,
    write_kinematics_csv,
    write_kinematics_intervals_csv,
    write_manifest,
)
from .engine import Diagnosis, diagnose  # noqa: E402
from .gravimetry import GravimetryResult, WearRateFit, fit_wear_rate, process_bundle_gravimetry, process_gravimetry
from .scans import (
    Alignment,
    ICPInfo,
    PlateauRegion,
    Registration,
    ScanAlignmentError,
    ScanData,
    ScanDeviation,
    align_scans,
    default_reference_mask,
    deviation_map,
    estimate_normals,
    icp,
    load_bundle_scans,
    load_scan,
    register_to_model,
    rotation_angle_deg,
    scan_deviation,
    scan_noise_estimate,
    surface_height,
)

__all__ = [
    "diagnose",
    "Diagnosis",
    # bundle
    "MANIFEST_NAME",
    "KINEMATICS_COLUMNS",
    "REQUIRED_KINEMATICS_COLUMNS",
    "KINEMATICS_TO_WAVEFORM",
    "GRAVIMETRY_COLUMNS",
    "DEVIATION_COLUMNS",
    "DEFAULT_KINEMATICS_UNCERTAINTY",
    "Bundle",
    "TestInfo",
    "Uncertainty",
    "MeasuredCycle",
    "GravimetryTable",
    "DeviationMap",
    "load_bundle",
    "check_scan_matches",
    "manifest_dict",
    "write_manifest",
    "write_kinematics_csv",
    "write_kinematics_intervals_csv",
    "write_gravimetry_csv",
    "write_deviation_csv",
    "write_bundle",
    # gravimetry
    "GravimetryResult",
    "WearRateFit",
    "fit_wear_rate",
    "process_gravimetry",
    "process_bundle_gravimetry",
    # scans
    "ScanData",
    "ScanAlignmentError",
    "ICPInfo",
    "Alignment",
    "Registration",
    "ScanDeviation",
    "PlateauRegion",
    "default_reference_mask",
    "load_scan",
    "load_bundle_scans",
    "estimate_normals",
    "icp",
    "align_scans",
    "register_to_model",
    "surface_height",
    "deviation_map",
    "scan_noise_estimate",
    "scan_deviation",
    "rotation_angle_deg",
]
