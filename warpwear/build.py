"""Build once from the configuration: a :class:`~warpwear.config.Config` becomes the device, the implant,
the boundary conditions and the models of a run, here and nowhere else.

Every job (contact cycle, wear run, sensitivity, diagnosis) starts from :func:`setup`, which returns a
frozen :class:`Setup`; the contact model and the wear simulation of a setup come from
:func:`contact_model` and :func:`wear_simulation`. A new boundary condition is a file in
:mod:`warpwear.loadings`; a new implant source a branch of :func:`implant`; a new contact model a branch
of :func:`contact_model`.

Units: mm, N, MPa, s, deg.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from .config import Config, ImplantConfig, LoadingConfig

__all__ = [
    "Setup",
    "setup",
    "implant",
    "positioned",
    "resolved_implant_config",
    "boundary_conditions",
    "contact_model",
    "wear_simulation",
]


@dataclass(frozen=True, eq=False)
class Setup:
    """What a configuration describes, built once: the static inputs of every job.

    ``config`` carries the resolved device, so that the resolved configuration written next to a result
    says where it ran.
    """

    config: Config
    device: str
    """Warp device name (``cpu``, ``cuda:0``)."""
    implant: object
    """The assembled :class:`~warpwear.implant.Implant` (femur and inlay surfaces) [mm]."""
    bc: object
    """The :class:`~warpwear.waveforms.BoundaryConditions` of one cycle."""


def implant(cfg: ImplantConfig):
    """The :class:`~warpwear.implant.Implant` an ``[implant]`` table describes, placed by its
    ``[implant.position]`` offset."""
    return positioned(_unplaced_implant(cfg), cfg.position)


def positioned(implant_, position):
    """``implant_`` with its inlay moved by a position offset (:class:`~warpwear.config.InlayPosition`):
    nodes and normals of the articulating surface and the closed inlay mesh; thickness, areas, condyles
    and edge distances are those of the rigidly moved surface, unchanged."""
    import numpy as np

    from .frame import inlay_placement

    if position.is_zero:
        return implant_
    R, t = inlay_placement(position.ap_mm, position.ml_mm, position.ie_deg, position.slope_deg)
    s = implant_.inlay
    inlay = dataclasses.replace(s, points=s.points @ R.T + t, normals=s.normals @ R.T)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    mesh = implant_.inlay_mesh.copy()
    mesh.apply_transform(T)
    return dataclasses.replace(implant_, inlay=inlay, inlay_mesh=mesh)


def _unplaced_implant(cfg: ImplantConfig):
    from .geometry.mesh_io import MeshFrame
    from .implant import Implant

    if cfg.kind == "builtin":
        return Implant.builtin(
            cfg.builtin,
            inlay_resolution_mm=cfg.inlay_resolution_mm,
            femur_resolution_mm=cfg.femur_resolution_mm,
            knee_side=cfg.knee_side,
        )

    def frame(axes, rotation, origin):
        return MeshFrame(
            units=cfg.units,
            axes=tuple(axes),
            rotation_deg=tuple(rotation),
            origin=tuple(origin) if origin is not None else (0.0, 0.0, 0.0),
            mirror=cfg.mirror,
        )

    return Implant.from_files(
        cfg.femur_file,
        cfg.inlay_file,
        femur_frame=frame(cfg.femur_axes, cfg.femur_rotation_deg, cfg.femur_origin),
        inlay_frame=frame(cfg.inlay_axes, cfg.inlay_rotation_deg, cfg.inlay_origin),
        find_femur_origin=cfg.femur_origin is None,
        find_inlay_origin=cfg.inlay_origin is None,
        placement=cfg.placement,
        seat_offset_mm=cfg.seat_offset_mm,
        femur_position_mm=cfg.femur_position_mm,
        femur_axis=cfg.femur_axis,
        inlay_back_path=cfg.inlay_back_file,
        inlay_thickness_mm=cfg.inlay_thickness_mm,
        inlay_resolution_mm=cfg.inlay_resolution_mm,
        femur_resolution_mm=cfg.femur_resolution_mm,
        remesh=cfg.remesh,
        knee_side=cfg.knee_side,
        max_normal_angle_deg=cfg.max_normal_angle_deg,
    )


def resolved_implant_config(cfg: ImplantConfig, implant_) -> ImplantConfig:
    """``cfg`` with what building the implant found (origins, femur rotation, placement) written in, so
    that the resolved configuration next to a result rebuilds the same implant without searching."""
    found = implant_.resolved_config() if hasattr(implant_, "resolved_config") else {}
    if cfg.kind != "mesh" or not found:
        return cfg
    return dataclasses.replace(cfg, **{k: tuple(v) if isinstance(v, list) else v for k, v in found.items()})


def boundary_conditions(cfg: LoadingConfig):
    """The :class:`~warpwear.waveforms.BoundaryConditions` of one cycle a ``[loading]`` table describes."""
    from .loadings import boundary_conditions as build_bc

    return build_bc(cfg)


def setup(
    config: Config | None = None, *, device: str | None = None, implant_=None, bc=None, bounds: str = "warn"
) -> Setup:
    """Build the device, implant and boundary conditions of ``config`` (default: the built-in implant under
    ISO 14243-1). ``device`` overrides the configuration's; ``implant_`` and ``bc`` replace the ones the
    configuration describes (an implant already built, or the same test driven by another trajectory).
    ``bounds`` says what values outside the tested bounds do (``"warn"``, or ``"refuse"`` for a wear run;
    :func:`warpwear.plausibility.check_bounds`)."""
    from .plausibility import check_setup
    from .warp_runtime import resolve_device
    from .waveforms.base import unit_checks

    config = config or Config.default()
    dev = resolve_device(device or config.device)
    built_bc, built_implant = bc is None, implant_ is None
    if built_bc:
        with unit_checks(config.checks.units):
            bc = boundary_conditions(config.loading)
    built = implant(config.implant) if built_implant else implant_
    s = Setup(
        config=config.replace(device=dev, implant=resolved_implant_config(config.implant, built)),
        device=dev,
        implant=built,
        bc=bc,
    )
    # [checks] of what was built here from the configuration (a caller's own bc or implant is its own)
    check_setup(s, bounds=bounds if built_bc else None, femur=built_implant)
    return s


def contact_model(implant_, params, device: str = "cpu"):
    """The contact model that ``params.model`` (``[contact] model``) names, of an implant on a device: the
    elastic foundation (``"ef"``, :class:`~warpwear.contact.model.ElasticFoundation`) or the finite-element
    inlay (``"fe"``, :class:`~warpwear.fe.contact.FiniteElementInlay`, meshed under the articulating
    surface down to the back of ``implant_.inlay_mesh``). Both serve the JAX cycle as well
    (:class:`~warpwear.diff.CycleProblem`)."""
    from .contact.model import ElasticFoundation

    if params.model == "ef":
        return ElasticFoundation(implant_.femur, implant_.inlay, params, device=device)
    from .fe.contact import FiniteElementInlay

    return FiniteElementInlay(
        implant_.femur, implant_.inlay, params, device, inlay_mesh=getattr(implant_, "inlay_mesh", None)
    )


def wear_simulation(s: Setup, *, cycles: float | None = None, frequency_Hz: float | None = None, model=None):
    """The adaptive wear-step loop (:class:`~warpwear.wear.simulate.WearSimulation`) of a setup, to
    ``cycles`` (default: ``[run] cycles``) at ``frequency_Hz`` (default: ``[run]``'s, else the loading's);
    ``model``: the contact model to use (default: built from the setup's implant)."""
    from .wear.simulate import WearSimulation

    cfg = s.config
    run = cfg.run
    if cycles is not None:
        run = dataclasses.replace(run, cycles=float(cycles))
    if frequency_Hz is not None:
        run = dataclasses.replace(run, frequency_Hz=float(frequency_Hz))
    return WearSimulation(
        s.implant,
        s.bc,
        contact=cfg.contact,
        solver=cfg.solver,
        wear=cfg.wear,
        creep=cfg.creep,
        run=run,
        device=s.device,
        fingerprint=cfg.replace(run=run).fingerprint(),
        model=model,
    )
