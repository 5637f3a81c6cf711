"""The elastic foundation in Warp kernels: the contact model of one run, or of many independent runs at once.

:class:`ElasticFoundation` holds the device arrays of the femur (shared) and, per run, of an inlay (same
node count), the contact parameters and the per-pair caches (femoral face found last, clearance and
odometer, per run and increment and node). The :class:`~warpwear.contact.model.ContactModel` methods
act on run 0 (a single run is a batch of one); ``run=`` and the ``*_runs`` methods address the others,
and :mod:`warpwear.contact.device_newton` solves all runs' cycles on the device.

Units: mm, N, MPa, rad (inside), N mm for moments.
"""

from __future__ import annotations

import numpy as np

from ..geometry.surface import FemurSurface, InlaySurface
from .model import ContactEvaluation, ContactFields, ContactParams, _unpack_evaluation

__all__ = ["ElasticFoundation"]

FIELD_NAMES = tuple(
    "penetration_mm pressure_MPa contact_fraction normal_force_N friction_force_N slip_mm generalized_force".split()
)


class ElasticFoundation:
    """Rigid femur on elastic-foundation inlays, evaluated by Warp kernels on ``device`` (see the module
    docstring). ``runs`` independent runs share the femur; each has its own inlay (``set_inlay(...,
    run=r)``: the same node count), contact parameters and time step."""

    def __init__(
        self,
        femur: FemurSurface,
        inlay: InlaySurface,
        params: ContactParams = ContactParams(),
        device: str = "cpu",
        *,
        runs: int = 1,
    ):
        import warp as wp

        from ..warp_runtime import init_warp

        init_warp()
        self.device = str(wp.get_device(device))
        self.femur = femur
        self.runs = int(runs)
        d = self.device
        self._mesh = femur.warp_mesh(d)
        self._fverts = wp.array(femur.vertices, dtype=wp.vec3d, device=d)
        self._fnormals = wp.array(femur.corner_normals.reshape(-1, 3), dtype=wp.vec3d, device=d)
        self._ffaces = wp.array(femur.faces.astype(np.int32), dtype=wp.vec3i, device=d)
        self._fadj = wp.array(femur.face_adjacency.astype(np.int32), dtype=wp.vec3i, device=d)
        self._run_params = [params] * self.runs
        self._time_steps = np.full(self.runs, 0.005)
        self._params = wp.zeros((self.runs, 4), dtype=wp.float64, device=d)
        self._build_seed_grid(params.search_radius_mm)
        self._K = -1
        self._foot_at = None  # (run, poses) of the last fraction_reach foot points, while they are held
        self._inlays: list = [None] * self.runs
        self._allocate_nodes(inlay.node_count)
        self._reach = wp.zeros((self.runs, 2), dtype=wp.float64, device=d)  # from the origin and the z axis
        self._reach_host = np.zeros((self.runs, 2))
        for r in range(self.runs):
            self.set_inlay(inlay, run=r)
            self._upload_params(r)

    # -- state ---------------------------------------------------------------------------------------

    def _allocate_nodes(self, N: int) -> None:
        import warp as wp

        d, R = self.device, self.runs
        self._node_arrays = {
            "points": wp.zeros((R, N), dtype=wp.vec3d, device=d),
            "normals": wp.zeros((R, N), dtype=wp.vec3d, device=d),
            "areas": wp.zeros((R, N), dtype=wp.float64, device=d),
            "thickness": wp.zeros((R, N), dtype=wp.float64, device=d),
            "edge_distance": wp.zeros((R, N), dtype=wp.float64, device=d),
        }
        self._K = -1  # the caches hold the old node count

    @property
    def inlay(self) -> InlaySurface:
        """The inlay of run 0."""
        return self._inlays[0]

    @property
    def params(self) -> ContactParams:
        """The contact parameters of run 0."""
        return self._run_params[0]

    @property
    def time_step_s(self) -> float:
        return float(self._time_steps[0])

    def _build_seed_grid(self, search_radius_mm: float, cell_mm: float = 1.0) -> None:
        """Closest femoral face of the centre of every cell of a grid around the femur (femoral frame)."""
        import warp as wp

        from ..kernels.geometry import seed_grid

        margin = search_radius_mm + 2.0 * cell_mm
        lo = self.femur.vertices.min(axis=0) - margin
        hi = self.femur.vertices.max(axis=0) + margin
        dims = tuple(int(n) for n in np.ceil((hi - lo) / cell_mm))
        self._grid_origin = wp.vec3d(*lo)
        self._grid_cell = float(cell_mm)
        self._grid_face = wp.zeros(dims, dtype=wp.int32, device=self.device)
        self._grid_dist = wp.zeros(dims, dtype=wp.float32, device=self.device)
        wp.launch(
            seed_grid,
            dim=dims,
            inputs=[self._mesh.id, self._grid_origin, self._grid_cell, float(margin + 2.0 * cell_mm)],
            outputs=[self._grid_face, self._grid_dist],
            device=self.device,
        )

    def set_inlay(self, inlay: InlaySurface, *, run: int = 0) -> None:
        """Use a new (e.g. worn, or moved) articulating surface with the same nodes for ``run``. The caches
        stay valid: each node's displacement is added to its pairs' motion since their clearances were
        measured (``node_moved``), so that these keep skipping only the pairs that cannot touch."""
        N = self._node_arrays["points"].shape[1]
        if inlay.node_count != N:
            if self.runs > 1:
                raise ValueError(f"the inlay has {inlay.node_count} nodes; this model's runs have {N}")
            self._allocate_nodes(inlay.node_count)
        old = self._inlays[run]
        self._inlays[run] = inlay
        self._foot_at = None
        for name, arr in self._node_arrays.items():
            arr[run].assign(np.ascontiguousarray(getattr(inlay, name), dtype=np.float64))
        self._reach_host[run] = [np.linalg.norm(inlay.points[:, :n], axis=1).max() for n in (3, 2)]
        self._reach.assign(self._reach_host)
        if self._K > 0:  # a node that moved by d can have come d closer to the femur: add d to its pairs' motion
            import warp as wp

            from ..kernels.contact_newton import node_moved

            d = self.device
            moved = np.full(N, np.inf) if old is None else np.linalg.norm(inlay.points - old.points, axis=1)
            moved = wp.array(moved, dtype=wp.float64, device=d)
            wp.launch(node_moved, (self._K, N), inputs=[moved, run], outputs=[self._odometer_at], device=d)

    def set_time_step(self, time_step_s: float, *, run: int | None = None) -> None:
        """Duration of one increment [s] (sets the friction regularisation slip) of ``run`` (default: all)."""
        for r in range(self.runs) if run is None else (run,):
            self._time_steps[r] = float(time_step_s)
            self._upload_params(r)

    def set_params(self, params: ContactParams, *, run: int | None = None) -> None:
        """Change the contact parameters (modulus, friction, ...) of ``run`` (default: all), keeping
        geometry and caches. The law, search radius and edge width are those of run 0 for all runs."""
        self._foot_at = None
        for r in range(self.runs) if run is None else (run,):
            self._run_params[r] = params
            self._upload_params(r)

    def _upload_params(self, run: int) -> None:
        self._params[run].assign(self._run_params[run].as_array(float(self._time_steps[run])))

    def reset(self, *, run: int | None = None) -> None:
        """Forget what the caches of ``run`` (default: all) know: the clearances and odometers are cleared
        (the next evaluation measures every pair within the search radius again); the cached faces stay,
        as the seeds of the walks. Neither changes a result: each pair's foot face is found the same from
        any seed (the normal projection is unique, and a walk that does not reach it falls back to the
        BVH), and a pair is skipped only where it contributes nothing. The arrays are refilled in place:
        CUDA graphs stay valid."""
        self._foot_at = None
        if self._K <= 0:
            return
        sel = slice(None) if run is None else run
        self._clearance[sel].fill_(-1.0e30)
        self._odometer_at[sel].zero_()
        self._odometer[sel].zero_()
        self._last_pose[sel].fill_(np.nan)

    def caches(self, K: int) -> None:
        """Per-pair caches of all runs for cycles of K increments (allocated when K changes)."""
        import warp as wp

        if K == self._K:
            return
        d, N, R = self.device, self._node_arrays["points"].shape[1], self.runs
        self._K = K
        self._foot_at = None
        self._cache = wp.full((R, K, N), -1, dtype=wp.int32, device=d)
        # per pair: lower bound of the clearance and the odometer reading when it was measured
        self._clearance = wp.full((R, K, N), -1.0e30, dtype=wp.float32, device=d)
        self._odometer_at = wp.zeros((R, K, N), dtype=wp.float64, device=d)
        self._odometer = wp.zeros((R, K), dtype=wp.float64, device=d)
        self._last_pose = wp.full((R, K), np.nan, dtype=_vec6d(), device=d)
        self._buffers: dict = {}
        self._newton: dict = {}

    def device_newton(self, K: int, max_iterations: int):
        """The device solve (:class:`~warpwear.contact.device_newton.DeviceNewton`) of all runs for cycles
        of K increments, built once per (K, max_iterations)."""
        from .device_newton import DeviceNewton

        self.caches(K)
        key = (K, int(max_iterations))
        if key not in self._newton:
            self._newton[key] = DeviceNewton(self, K, max_iterations)
        return self._newton[key]

    def _rows(self, B: int) -> dict:
        """Device buffers of a batch of B rows (packed input, pose frames, packed output)."""
        import warp as wp

        from ..kernels.contact_newton import BATCH_WIDTH, OUT_WIDTH

        key = ("rows", B)
        if key not in self._buffers:
            d = self.device
            self._buffers[key] = {
                "batch": wp.zeros((B, BATCH_WIDTH), dtype=wp.float64, device=d),
                "frames": (
                    wp.zeros(B, dtype=wp.mat33d, device=d),
                    wp.zeros(B, dtype=wp.vec3d, device=d),
                    wp.zeros((B, 3), dtype=wp.mat33d, device=d),
                    wp.zeros((B, 3, 3), dtype=wp.mat33d, device=d),
                    wp.zeros(B, dtype=wp.mat33d, device=d),
                    wp.zeros(B, dtype=wp.vec3d, device=d),
                    wp.zeros((B, 3), dtype=wp.mat33d, device=d),
                ),
                "out": wp.zeros((B, OUT_WIDTH), dtype=wp.float64, device=d),
                "host": np.zeros((B, BATCH_WIDTH)),
            }
        return self._buffers[key]

    # -- launches (shared by the host path and the device Newton) ---------------------------------------

    def _all_rows(self, B: int):
        """Evaluation flags (1) for B packed rows."""
        import warp as wp

        key = ("ones", B)
        if key not in self._buffers:
            self._buffers[key] = wp.ones(B, dtype=wp.int32, device=self.device)
        return self._buffers[key]

    def launch_evaluation(self, buf: dict, evaluate, jacobian: bool, split: bool = True) -> None:
        """Odometer, pose frames and the contact kernel for the packed rows of ``buf`` whose ``evaluate``
        flag (one per row) is 1, on the device and without a host synchronisation: the forces and tangents
        land in ``buf["out"]`` (zeroed by the caller). ``split``: the rows are distinct (run, increment)
        pairs, so a CPU launch may be split over the cores (:func:`~warpwear.warp_runtime.launch_split`)."""
        import warp as wp

        from ..kernels import contact_newton as kn
        from ..warp_runtime import launch_split

        B = buf["batch"].shape[0]
        d = self.device
        self._foot_at = None  # the clearances change
        wp.launch(
            kn.advance_odometer,
            dim=B,
            inputs=[buf["batch"], self._reach, evaluate],
            outputs=[self._last_pose, self._odometer],
            device=d,
        )
        wp.launch(kn.pose_frames, dim=B, inputs=[buf["batch"]], outputs=list(buf["frames"]), device=d)
        a = self._node_arrays
        p = self.params

        def arguments(r0, r1):  # the rows r0:r1 (launch_split splits a CPU launch over the cores)
            f = [x[r0:r1] for x in buf["frames"]]
            inputs = [
                self._mesh.id,
                self._fverts,
                self._fnormals,
                self._ffaces,
                self._fadj,
                a["points"],
                a["normals"],
                a["areas"],
                a["thickness"],
                a["edge_distance"],
                *f,
                self._grid_origin,
                self._grid_cell,
                self._grid_face,
                self._grid_dist,
                buf["batch"][r0:r1],
                self._odometer,
                evaluate[r0:r1],
                self._params,
                p.law_id,
                float(p.search_radius_mm),
                float(p.edge_width_mm),
                int(jacobian),
            ]
            return inputs, [self._cache, self._clearance, self._odometer_at, buf["out"][r0:r1]]

        launch_split(kn.contact_newton, (B, a["points"].shape[1]), arguments, d, split=split)

    def _pack(self, poses, poses_prev, rows, run: int) -> dict:
        from ..kernels import contact_newton as kn

        B = len(poses)
        buf = self._rows(B)
        host = buf["host"]
        host[:, kn.B_POSE : kn.B_POSE + 6] = poses
        host[:, kn.B_PREV : kn.B_PREV + 6] = poses_prev
        host[:, kn.B_ROW] = rows
        host[:, kn.B_RUN] = run
        buf["batch"].assign(host)
        return buf

    # -- ContactModel (run 0 unless ``run`` is given) ---------------------------------------------------

    def evaluate(
        self,
        poses: np.ndarray,
        poses_prev: np.ndarray,
        *,
        jacobian: bool = True,
        rows: np.ndarray | None = None,
        cycle_increments: int | None = None,
        run: int = 0,
    ) -> ContactEvaluation:
        """Evaluate the increments ``rows`` (default: all) of a cycle of ``cycle_increments`` (default:
        ``len(poses)``) of ``run`` at ``poses`` (B, 6) with previous poses ``poses_prev`` (B, 6)."""
        poses = np.asarray(poses, dtype=np.float64)
        B = len(poses)
        self.caches(B if cycle_increments is None else int(cycle_increments))
        rows = np.arange(B) if rows is None else np.asarray(rows, dtype=np.int64)
        buf = self._pack(poses, np.asarray(poses_prev, dtype=np.float64), rows, run)
        buf["out"].zero_()
        self.launch_evaluation(buf, self._all_rows(B), jacobian, split=len(np.unique(rows)) == B)
        return _unpack_evaluation(buf["out"].numpy(), jacobian)

    def foot_points(self, poses: np.ndarray, *, run: int = 0, fraction_reach: bool = False) -> tuple:
        """Femoral face (-1 where no contact is possible) and barycentric coordinates of the foot point of
        every (increment, node) of ``run``, as warp arrays (K, N) (with ``fraction_reach``, FAR_FIELD pairs
        too: for the Warp field kernel only)."""
        poses = np.asarray(poses, dtype=np.float64)
        K = len(poses)
        self.caches(K)
        buf = self._pack(poses, poses, np.arange(K), run)
        self.launch_foot_points(buf, self._all_rows(K), fraction_reach=fraction_reach)
        self._foot_at = (run, poses.copy()) if fraction_reach else None
        out = self.field_buffers(K)
        return out["contact_face"][run], out["bary"][run]

    def field_foot_points(
        self, poses: np.ndarray, *, run: int = 0, reuse: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """Foot faces (K, N) and barycentric coordinates (K, N, 3) of ``run`` at ``poses`` for the field kernel
        of the differentiable cycle, as new host arrays: :meth:`foot_points` with ``fraction_reach``, the
        pairs beyond the reach of contact marked FAR_FIELD or left out (``contact_newton.leave_out_far``).
        ``reuse``: where the last foot points this model computed are those (as :meth:`fields` computes
        them at a converged cycle's poses, and nothing has been evaluated or changed since), take them
        instead of computing them again (the same arrays)."""
        import warp as wp

        from ..kernels import contact_newton as kn
        from ..warp_runtime import launch_split

        poses = np.asarray(poses, dtype=np.float64)
        held = self._foot_at
        if reuse and held is not None and held[0] == run and np.array_equal(held[1], poses):
            out = self.field_buffers(len(poses))
            face, bary = out["contact_face"][run], out["bary"][run]
        else:
            face, bary = self.foot_points(poses, run=run, fraction_reach=True)
        outs = [wp.empty(face.shape, dtype=wp.int32, device=self.device), wp.empty_like(bary)]
        a = self._node_arrays

        def arguments(r0, r1):  # the increments r0:r1, whole arrays (each reads the increment before its own)
            return [face, bary, self._clearance, a["areas"], run, r0], outs

        launch_split(kn.leave_out_far, face.shape, arguments, self.device)
        return outs[0].numpy(), outs[1].numpy()

    def launch_foot_points(self, buf: dict, evaluate, *, fraction_reach: bool, split: bool = True) -> None:
        """Odometer, pose frames and the foot-point kernel for the packed rows of ``buf`` whose ``evaluate``
        flag is 1 (no sync); ``fraction_reach``: mark the pairs beyond the reach of any contact instead of
        projecting them (the Warp field kernel's shortcut; see ``contact_newton.foot_points``); ``split``: as
        :meth:`launch_evaluation`'s."""
        import warp as wp

        from ..kernels import contact_newton as kn
        from ..warp_runtime import launch_split

        B = buf["batch"].shape[0]
        d = self.device
        self._foot_at = None  # foot_points sets it after this launch
        wp.launch(
            kn.advance_odometer,
            dim=B,
            inputs=[buf["batch"], self._reach, evaluate],
            outputs=[self._last_pose, self._odometer],
            device=d,
        )
        wp.launch(kn.pose_frames, dim=B, inputs=[buf["batch"]], outputs=list(buf["frames"]), device=d)
        out = self.field_buffers(self._K)
        a = self._node_arrays

        def arguments(r0, r1):  # the rows r0:r1 (distinct increments: each writes its own entries)
            rot, trans = buf["frames"][0][r0:r1], buf["frames"][1][r0:r1]
            inputs = [self._mesh.id, self._fverts, self._fnormals, self._ffaces, self._fadj, a["points"], rot]
            inputs += [trans, self._grid_origin, self._grid_cell, self._grid_face, self._grid_dist]
            inputs += [buf["batch"][r0:r1], self._odometer, a["areas"], evaluate[r0:r1]]
            inputs += [float(self.params.search_radius_mm), int(fraction_reach)]
            return inputs, [self._cache, self._clearance, self._odometer_at, out["bary"], out["contact_face"]]

        launch_split(kn.foot_points, (B, a["points"].shape[1]), arguments, d, split=split)

    def field_buffers(self, K: int) -> dict:
        """Per-pair output arrays (runs, K, N) of the field kernels (every entry of an evaluated run is
        written by each launch)."""
        import warp as wp

        from ..kernels.contact_funcs import vec6d

        key = ("fields", K)
        if key not in self._buffers:
            d, N, R = self.device, self._node_arrays["points"].shape[1], self.runs
            types = (wp.float64, wp.float64, wp.float64, wp.vec3d, wp.vec3d, wp.vec3d, vec6d)
            self._buffers[key] = {
                "bary": wp.zeros((R, K, N), dtype=wp.vec3d, device=d),
                "contact_face": wp.zeros((R, K, N), dtype=wp.int32, device=d),
                "fields": [wp.zeros((R, K, N), dtype=t, device=d) for t in types],
            }
        return self._buffers[key]

    def launch_fields(self, poses, poses_prev, evaluate) -> list:
        """The field kernel for all runs at ``poses`` / ``poses_prev`` (warp arrays (runs, K) of vec6d) with
        the foot points of the last :meth:`launch_foot_points`; returns the output arrays (no sync)."""
        from ..kernels.contact_fields import contact_fields
        from ..warp_runtime import launch_split

        K = poses.shape[1]
        outs = self.field_buffers(K)
        a = self._node_arrays

        def arguments(k0, k1):  # the increments k0:k1 (each writes only its own entries)
            inputs = [outs["contact_face"][:, k0:k1], outs["bary"][:, k0:k1], poses[:, k0:k1]]
            inputs += [poses_prev[:, k0:k1], self._fverts, self._fnormals, self._ffaces, a["points"]]
            inputs += [a["normals"], a["areas"], a["thickness"], evaluate, self._params, self.params.law_id]
            return inputs, [x[:, k0:k1] for x in outs["fields"]]

        launch_split(contact_fields, (self.runs, K, a["points"].shape[1]), arguments, self.device, axis=1)
        return outs["fields"]

    def fields(self, poses: np.ndarray, poses_prev: np.ndarray, *, run: int = 0) -> ContactFields:
        """Per-node contact fields of ``run`` at converged poses (K, 6) (see ContactFields)."""
        import warp as wp

        poses = np.asarray(poses, dtype=np.float64)
        K = len(poses)
        face, bary = self.foot_points(poses, run=run, fraction_reach=True)
        only = np.zeros(self.runs, dtype=np.int32)
        only[run] = 1
        p = np.zeros((self.runs, K, 6))
        pp = np.zeros((self.runs, K, 6))
        p[run], pp[run] = poses, np.asarray(poses_prev, dtype=np.float64)
        d = self.device
        outs = self.launch_fields(
            wp.array(p, dtype=_vec6d(), device=d),
            wp.array(pp, dtype=_vec6d(), device=d),
            wp.array(only, dtype=wp.int32, device=d),
        )
        return ContactFields(**{n: o[run] for n, o in zip(FIELD_NAMES, outs, strict=True)}, face=face, bary=bary)

    def vertical_clearance(self, poses: np.ndarray, *, run: int = 0) -> np.ndarray:
        """Smallest vertical gap [mm] between the inlay nodes of ``run`` and the femur at each pose, (K,);
        negative values are not measured: call it at poses lifted clear of the inlay."""
        import warp as wp

        from ..frame import rotation
        from ..kernels.geometry import femur_clearance

        poses = np.asarray(poses, dtype=np.float64)
        K = len(poses)
        R = rotation(poses)
        inlay = self._inlays[run]
        # a subset of about 1500 nodes is enough to place the femur to within a few hundredths of a mm
        stride = max(1, inlay.node_count // 1500)
        nodes = wp.array(inlay.points[::stride], dtype=wp.vec3d, device=self.device)
        d = self.device
        out = wp.zeros((K, nodes.shape[0]), dtype=wp.float64, device=d)
        frames = [wp.array(R, dtype=wp.mat33d, device=d), wp.array(poses[:, :3], dtype=wp.vec3d, device=d)]
        wp.launch(
            femur_clearance, dim=out.shape, inputs=[self._mesh.id, nodes, *frames, 50.0], outputs=[out], device=d
        )
        return out.numpy().min(axis=1)


def _vec6d():
    from ..kernels.contact_funcs import vec6d

    return vec6d
