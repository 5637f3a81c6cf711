"""Before/after scans of a wear specimen: loading, rigid alignment and the axial deviation map.

Units: mm and deg at the interface (rotations are solved in radians inside). Frames: a scan comes in
its scanner's frame; :func:`register_to_model` maps the before-scan into the model's tibial frame
(x anterior, y left, z superior); :func:`align_scans` maps the after-scan onto the before-scan;
:func:`deviation_map` then samples both at the model's articulating-surface nodes.

The pipeline of one specimen (:func:`scan_deviation` runs it):

1. :func:`load_scan` both files (meshes keep their faces; point clouds get PCA normals).
2. :func:`register_to_model`: principal-axes pre-alignment (the sign-flip candidates of the axes, best
   RMS kept), then point-to-plane ICP of the before-scan onto the model's closed inlay mesh. The size of
   the scan is checked first (:func:`~warpwear.diagnose.bundle.check_scan_matches`).
3. :func:`align_scans`: stage 1, trimmed ICP of the whole after-scan onto the whole before-scan (the
   trimming drops the worn region, whose residuals are the largest); stage 2, ICP restricted to an unworn
   reference region (default: the flat intercondylar plateau) with only (rx, ry, tz) free, since a plane
   fixes nothing else; the residual RMS there estimates the scanner noise.
4. :func:`deviation_map`: ``z_top_before - z_top_after`` at each node (positive: the surface moved down,
   wear plus creep).
"""

from .align import (
    Alignment,
    PlateauRegion,
    Registration,
    align_scans,
    default_reference_mask,
    reference_plane_covariance,
    register_to_model,
)
from .deviation import ScanDeviation, deviation_map, scan_deviation, scan_noise_estimate, surface_height
from .icp import DOF_NAMES, ICPInfo, icp, rotation_angle_deg
from .io import SCAN_SUFFIXES, ScanAlignmentError, ScanData, estimate_normals, load_bundle_scans, load_scan
from .read import ReadOperator, ReadOperators, height_read_operator

__all__ = [
    "ReadOperator",
    "ReadOperators",
    "height_read_operator",
    "SCAN_SUFFIXES",
    "DOF_NAMES",
    "ScanAlignmentError",
    "ScanData",
    "ICPInfo",
    "PlateauRegion",
    "default_reference_mask",
    "Alignment",
    "Registration",
    "ScanDeviation",
    "load_scan",
    "load_bundle_scans",
    "estimate_normals",
    "icp",
    "align_scans",
    "register_to_model",
    "reference_plane_covariance",
    "surface_height",
    "deviation_map",
    "scan_noise_estimate",
    "scan_deviation",
    "rotation_angle_deg",
]
