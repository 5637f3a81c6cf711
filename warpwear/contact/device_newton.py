"""The cyclic Newton solve of one or many runs on the device: no host round trip per iteration.

:class:`DeviceNewton` runs the algorithm of ``solver._cyclic_newton`` (see the module docstring of
:mod:`warpwear.contact.solver`) with the kernels of ``kernels/cycle_newton.py`` for every run of an
:class:`~warpwear.contact.foundation.ElasticFoundation` at once: the contact evaluation, the residual with
the applied loads and restraints, the block step and its recurrence over the increments, the trust region
and the backtracking all stay on the device. A run that converges (or stalls) stops while the others go on.

On a CUDA device one Newton iteration is captured once as a CUDA graph (``wp.ScopedCapture``) and the
iterations run inside ``wp.capture_while`` on the device's count of runs still going (where the driver
has conditional graph nodes, CUDA 12.4+; otherwise the graph is replayed from a host loop that reads that
count once per iteration). On the CPU the same launches run directly, the host reading the flags in
place (no copies).

Units: mm, N, N mm, rad inside.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from ..kernels import cycle_newton as cn
from ..kernels import cycle_residual as cr
from ..warp_runtime import init_warp

init_warp()

__all__ = ["DeviceNewton", "RunProblem", "DeviceRun"]


@dataclass(frozen=True)
class RunProblem:
    """One run's cycle for the device solve: boundary conditions, solver settings, start poses."""

    bc: object
    """:class:`~warpwear.waveforms.BoundaryConditions` (K increments)."""
    params: object
    """:class:`~warpwear.contact.solver.SolverParams`."""
    poses: np.ndarray
    """Start poses (K, 6) [mm, rad] (prescribed components set)."""
    axial_y_mm: float
    """ML position of the axial-force line [mm] (signed for the knee side)."""
    first_prev: np.ndarray | None = None
    """Pose before increment 0 (non-periodic cycles; None: increment 0 does not slide)."""


@dataclass
class DeviceRun:
    """The outcome of one run's device solve (what ``newton._Newton`` holds on the host path)."""

    poses: np.ndarray
    prev: np.ndarray
    R: np.ndarray
    D: np.ndarray
    L: np.ndarray
    ev: object
    iterations: int
    converged: bool
    converged_at: np.ndarray
    history: list


def _run_data(p: RunProblem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The per-run real data, integer data and loads table of ``kernels/cycle_residual.py``."""
    from .solver import free_dofs

    bc, sp = p.bc, p.params
    rs = bc.restraints
    rd = np.zeros(cr.RD_WIDTH)
    rd[[cr.RD_AX_X, cr.RD_AX_Y]] = bc.axial_force_ap_offset_mm, p.axial_y_mm
    rd[[cr.RD_AP_KA, cr.RD_AP_KP, cr.RD_AP_DZ, cr.RD_AP_SM]] = (
        rs.ap_stiffness_anterior_N_per_mm,
        rs.ap_stiffness_posterior_N_per_mm,
        rs.ap_dead_zone_mm,
        rs.smoothing_mm,
    )
    rd[[cr.RD_IE_K, cr.RD_IE_DZ, cr.RD_IE_SM]] = rs.ie_stiffness_Nm_per_deg, rs.ie_dead_zone_deg, rs.smoothing_deg
    rd[[cr.RD_TOL_F, cr.RD_TOL_M]] = sp.tol_force_N, sp.tol_moment_Nmm
    rd[[cr.RD_CAP_T, cr.RD_CAP_R]] = sp.max_step_mm, np.deg2rad(sp.max_step_deg)
    rd[[cr.RD_LIM_T, cr.RD_LIM_R]] = sp.max_free_translation_mm, np.deg2rad(sp.max_free_rotation_deg)
    ri = np.zeros(cr.RI_WIDTH, dtype=np.int32)
    ri[list(free_dofs(bc))] = 1
    ri[cr.RI_AP_FORCE] = bc.modes["ap"] == "force"
    ri[cr.RI_IE_FORCE] = bc.modes["ie"] == "force"
    ri[cr.RI_PERIODIC] = bool(sp.periodic)
    ri[cr.RI_MAX_IT] = sp.max_iterations
    loads = np.zeros((bc.increments, cr.LD_WIDTH))
    loads[:, cr.LD_AXIAL] = bc.axial_force_N
    for dof, col in (("ap", cr.LD_AP), ("ml", cr.LD_ML), ("ie", cr.LD_IE), ("vv", cr.LD_VV)):
        if bc.modes[dof] == "force":
            loads[:, col] = bc.targets[dof]
    return rd, ri, loads


class DeviceNewton:
    """The device solve of every run of ``model`` for cycles of K increments (buffers built once)."""

    def __init__(self, model, K: int, max_iterations: int):

        from ..kernels.contact_funcs import mat66d, vec6d
        from ..kernels.cycle_residual import LD_WIDTH, RD_WIDTH, RI_WIDTH, S_WIDTH, SF_WIDTH

        self.model = model
        self.K = int(K)
        self.max_iterations = int(max_iterations)
        R, d = model.runs, model.device
        self.device = d
        z = lambda shape, t: wp.zeros(shape, dtype=t, device=d)  # noqa: E731
        rows = (R, self.K)
        self.b = {
            "rd": z((R, RD_WIDTH), wp.float64),
            "ri": z((R, RI_WIDTH), wp.int32),
            "loads": z((R, self.K, LD_WIDTH), wp.float64),
            "first_prev": z(R, vec6d),
            "state": z((R, S_WIDTH), wp.int32),
            "state_f": z((R, SF_WIDTH), wp.float64),
            "history": z((R, self.max_iterations + 1), wp.float64),
            "any_active": z(1, wp.int32),
            "evaluate": z(R, wp.int32),
            "row_evaluate": z(R * self.K, wp.int32),
            "bad_count": z(R, wp.int32),
            "small": z(R, wp.int32),
            "x_last": z(R, vec6d),
        }
        for name in ("poses", "trial", "res", "res_t", "a", "step", "A"):
            self.b[name] = z(rows, vec6d)
        for name in ("D", "L", "D_t", "L_t", "Dinv", "M", "B"):
            self.b[name] = z(rows, mat66d)
        for name in ("best", "damp", "lam", "cap", "norm"):
            self.b[name] = z(rows, wp.float64)
        for name in ("ok", "stalled", "bad", "converged_at"):
            self.b[name] = z(rows, wp.int32)
        self.rows = model._rows(R * self.K)
        self._graph = None
        self._graph_key = None

    # -- one evaluation and one iteration (launches only: no host synchronisation) -----------------------

    def _evaluate(self, poses, res, D, L, backtrack: int) -> None:
        b, d, K = self.b, self.device, self.K
        R = self.model.runs
        wp.launch(
            cn.mark_evaluate,
            dim=(R, K),
            inputs=[b["state"], b["bad"], b["ri"], backtrack],
            outputs=[b["evaluate"], b["row_evaluate"]],
            device=d,
        )
        rows = b["row_evaluate"]
        wp.launch(cr.pack_rows, dim=(R, K), inputs=[poses, b["first_prev"], b["ri"], rows],
                  outputs=[self.rows["batch"]], device=d)  # fmt: skip
        out = self.rows["out"]
        wp.launch(cr.zero_rows, dim=out.shape, inputs=[rows], outputs=[out], device=d)
        self.model.launch_evaluation(self.rows, rows, True)
        wp.launch(
            cr.assemble,
            dim=(R, K),
            inputs=[out, poses, b["loads"], b["rd"], b["ri"], rows],
            outputs=[res, D, L],
            device=d,
        )

    def _status(self) -> None:

        b, d, R, K = self.b, self.device, self.model.runs, self.K
        wp.launch(cr.run_reset, dim=R, inputs=[b["state"], b["state_f"]], device=d)
        wp.launch(
            cr.status,
            dim=(R, K),
            inputs=[b["res"], b["rd"], b["ri"], b["state"]],
            outputs=[b["ok"], b["converged_at"], b["state_f"]],
            device=d,
        )
        b["any_active"].zero_()
        wp.launch(
            cr.run_control,
            dim=R,
            inputs=[self.max_iterations, b["ri"]],
            outputs=[b["state"], b["state_f"], b["history"], b["any_active"]],
            device=d,
        )

    def _step(self, final: int) -> None:

        b, d, R, K = self.b, self.device, self.model.runs, self.K
        wp.launch(
            cn.prepare_step,
            dim=(R, K),
            inputs=[b["res"], b["D"], b["L"], self.rows["out"], b["rd"], b["ri"], b["state"], final],
            outputs=[b["best"], b["stalled"], b["damp"], b["Dinv"], b["a"], b["M"]],
            device=d,
        )
        wp.launch(
            cn.recurrence,
            dim=R,
            inputs=[b["a"], b["M"], b["ri"], b["state"], final],
            outputs=[b["A"], b["B"], b["x_last"]],
            device=d,
        )

    def iteration(self, host_gate: bool) -> None:
        """One Newton iteration of every run that goes on: status, step, backtracking, acceptance.
        ``host_gate``: skip the backtracking evaluations no run needs (reads a flag: CPU only)."""

        from .newton import BACKTRACKS

        b, d, R, K = self.b, self.device, self.model.runs, self.K
        self._status()
        self._step(0)
        wp.launch(
            cn.trust_region,
            dim=(R, K),
            inputs=[b["a"], b["A"], b["B"], b["x_last"], b["rd"], b["damp"], b["state"]],
            outputs=[b["step"], b["cap"], b["norm"], b["lam"], b["bad"], b["state_f"]],
            device=d,
        )
        wp.launch(
            cn.coupled_length,
            dim=(R, K),
            inputs=[b["state"], b["state_f"]],
            outputs=[b["cap"], b["lam"]],
            device=d,
        )
        wp.copy(b["trial"], b["poses"])
        b["bad_count"].fill_(1)
        wp.launch(cn.count_bad, dim=R, inputs=[b["bad"], b["bad_count"], b["state"]], device=d)
        for attempt in range(BACKTRACKS + 1):
            if host_gate and not (b["state"].numpy()[:, cr.S_BAD] > 0).any():
                break
            wp.launch(
                cn.trial_poses,
                dim=(R, K),
                inputs=[b["poses"], b["step"], b["cap"], b["state"], int(attempt == BACKTRACKS)],
                outputs=[b["lam"], b["bad"], b["trial"]],
                device=d,
            )
            self._evaluate(b["trial"], b["res_t"], b["D_t"], b["L_t"], 1)
            wp.launch(
                cn.backtrack_test,
                dim=(R, K),
                inputs=[b["res"], b["res_t"], b["trial"], b["Dinv"], b["ok"], b["cap"], b["norm"], b["rd"],
                        b["ri"], b["evaluate"]],
                outputs=[b["lam"], b["bad"], b["bad_count"], b["state"], b["state_f"]],
                device=d,
            )  # fmt: skip
            wp.launch(
                cn.coupled_decision,
                dim=R,
                inputs=[b["lam"], b["evaluate"]],
                outputs=[b["state"], b["state_f"]],
                device=d,
            )
            wp.launch(
                cn.coupled_apply,
                dim=(R, K),
                inputs=[b["evaluate"], b["state"]],
                outputs=[b["lam"], b["bad"], b["bad_count"]],
                device=d,
            )
            wp.launch(cn.count_bad, dim=R, inputs=[b["bad"], b["bad_count"], b["state"]], device=d)
        wp.launch(cn.refused_coupled, dim=(R, K), inputs=[b["state"], b["ok"], b["lam"]], device=d)
        wp.launch(
            cn.accept,
            dim=(R, K),
            inputs=[b["state"], b["trial"], b["res_t"], b["D_t"], b["L_t"]],
            outputs=[b["poses"], b["res"], b["D"], b["L"]],
            device=d,
        )

    # -- the solve -----------------------------------------------------------------------------------

    def solve(self, problems: list) -> list[DeviceRun | None]:
        """Solve the cycles ``problems`` (one :class:`RunProblem` per run of the model; None: skip) and
        return one :class:`DeviceRun` per run (None where skipped)."""

        b = self.b
        self.model.caches(self.K)
        go = np.array([p is not None for p in problems], dtype=bool)
        self._upload(problems, go)
        # the first evaluation, at the start poses
        self._evaluate(b["poses"], b["res"], b["D"], b["L"], 0)
        if wp.get_device(self.device).is_cuda:
            self._run_cuda()
        else:
            while True:
                self.iteration(host_gate=True)
                if b["any_active"].numpy()[0] == 0:
                    break
        # the loop ends at a status that stopped every run: the last accepted state has been checked
        self._final_correction()
        return self._download(problems, go)

    def _run_cuda(self) -> None:
        """The iterations on a CUDA device: the first one directly (it loads the kernels' modules), then one
        iteration captured as a CUDA graph (once per solver) replayed inside a device-side while loop on the
        count of runs still going, or, without conditional graph nodes, from a host loop."""
        b = self.b
        key = (self.model.params.law_id, self.model.params.search_radius_mm, self.model.params.edge_width_mm)
        if self._graph is None or self._graph_key != key:
            self.iteration(host_gate=False)
            with wp.ScopedCapture(device=self.device) as cap:
                self.iteration(host_gate=False)
            self._graph, self._graph_key, self._loop = cap.graph, key, None
            if wp.is_conditional_graph_supported():
                with wp.ScopedCapture(device=self.device) as loop:
                    wp.capture_while(b["any_active"], while_body=self._graph)
                self._loop = loop.graph
        else:
            wp.capture_launch(self._graph)
        if self._loop is not None:
            wp.capture_launch(self._loop)
        else:
            while int(b["any_active"].numpy()[0]) > 0:
                wp.capture_launch(self._graph)

    @property
    def path(self) -> str:
        """How the iterations ran: ``cpu``, ``cuda graph + device loop`` or ``cuda graph + host loop``."""
        if not wp.get_device(self.device).is_cuda:
            return "cpu"
        return "cuda graph + device loop" if getattr(self, "_loop", None) is not None else "cuda graph + host loop"

    def _final_correction(self) -> None:

        b, d, R, K = self.b, self.device, self.model.runs, self.K
        self._step(1)
        b["small"].fill_(1)
        wp.launch(
            cn.correction_small,
            dim=(R, K),
            inputs=[b["A"], b["B"], b["x_last"], b["rd"], b["state"]],
            outputs=[b["small"]],
            device=d,
        )
        wp.launch(
            cn.final_correction,
            dim=(R, K),
            inputs=[b["A"], b["B"], b["x_last"], b["rd"], b["state"], b["small"]],
            outputs=[b["poses"]],
            device=d,
        )

    def _upload(self, problems, go) -> None:

        b, R, K = self.b, self.model.runs, self.K
        rd = np.zeros((R, cr.RD_WIDTH))
        ri = np.zeros((R, cr.RI_WIDTH), dtype=np.int32)
        loads = np.zeros((R, K, cr.LD_WIDTH))
        poses = np.zeros((R, K, 6))
        first = np.full((R, 6), np.nan)
        for r, p in enumerate(problems):
            if p is None:
                continue
            rd[r], ri[r], loads[r] = _run_data(p)
            poses[r] = p.poses
            if p.first_prev is not None:
                first[r] = p.first_prev
        state = np.zeros((R, cr.S_WIDTH), dtype=np.int32)
        state[:, cr.S_ACTIVE] = go
        state_f = np.zeros((R, cr.SF_WIDTH))
        state_f[:, cr.SF_LOWEST] = np.inf
        for name, value in (("rd", rd), ("ri", ri), ("loads", loads), ("poses", poses), ("first_prev", first),
                            ("state", state), ("state_f", state_f)):  # fmt: skip
            b[name].assign(value)
        b["best"].fill_(np.inf)
        b["damp"].fill_(1.0)
        b["stalled"].zero_()
        b["converged_at"].fill_(-1)
        b["history"].fill_(np.nan)

    def _download(self, problems, go) -> list:
        from .model import _unpack_evaluation
        from .solver import _shift

        b, K = self.b, self.K
        state = b["state"].numpy()
        host = {n: b[n].numpy() for n in ("poses", "res", "D", "L", "converged_at", "history")}
        out_rows = self.rows["out"].numpy()
        runs: list = []
        for r, p in enumerate(problems):
            if not go[r]:
                runs.append(None)
                continue
            poses = host["poses"][r].copy()
            hist = host["history"][r]
            it = int(state[r, cr.S_ITER])
            runs.append(
                DeviceRun(
                    poses=poses,
                    prev=_shift(poses, p.params.periodic, p.first_prev),
                    R=host["res"][r].copy(),
                    D=host["D"][r].copy(),
                    L=host["L"][r].copy(),
                    ev=_unpack_evaluation(out_rows[r * K : (r + 1) * K], True),
                    iterations=it,
                    converged=bool(state[r, cr.S_CONVERGED]),
                    converged_at=host["converged_at"][r].copy(),
                    history=[float(h) for h in hist[: it + 1] if np.isfinite(h)],
                )
            )
        return runs


def axial_y(bc, inlay) -> float:
    """ML position of the axial-force line [mm]: the medial offset points to +y for a right knee."""
    side = getattr(inlay, "knee_side", "right")
    return bc.axial_force_ml_offset_mm if side == "right" else -bc.axial_force_ml_offset_mm
