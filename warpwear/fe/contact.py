"""The finite-element inlay as a ``ContactModel``: rigid femur on a linear-elastic tetrahedral inlay.

Per increment, with the femoral pose ``q``:

1. the Warp kernel ``fe_pair_terms`` gives every node's rigid penetration ``g_i(q)`` (the overlap of the
   undeformed surfaces along the femur's normal, from the same foot points and osculating quadric as the
   elastic foundation), its gradient ``phi_q`` (``dg/dq = -phi_q``) and the generalised force on the femur
   per unit normal force ``b_i`` (normal force and regularised Coulomb friction);
2. on the nodes within the search radius of the femur, the complementarity problem
   ``f >= 0, S f - g >= 0, f (S f - g) = 0`` with the onset of contact rounded over
   ``contact_onset_mm`` as the foundation's (``warpwear.fe.lcp``, warm-started from the increment's
   previous forces, solved on the nodes within ``contact_band_mm`` of contact and checked on the rest) gives the nodal normal forces, with ``S`` the flexibility of the whole inlay condensed
   to the articulating nodes once per mesh (``warpwear.fe.elastic``); the pressure of a node is its force
   over its nodal area;
3. ``Q = sum_i f_i b_i``; its tangent ``D = dQ/dq`` is ``sum_i f_i db_i/dq`` at fixed forces (the
   curvature and friction terms of the elastic-foundation kernel, ``fe_pair_tangent``) plus the change of
   the forces, ``df_A/dq = -(D_A^-1 + S_AA)^-1 Phi_A`` (the condensed stiffness of the nodes in contact, rounded at
   the onset); friction gives
   ``L = dQ/dq_prev`` at fixed forces. Friction does not change the normal problem (the normal
   displacements of its tangential tractions are neglected, Goodman's approximation, as in the elastic
   foundation).

The compliance is recomputed when wear and creep have moved a node more than ``recompute_depth_mm`` from
where it was computed; a change of modulus only rescales it (linear elasticity: ``C ~ 1/E``).

Units: mm, N, MPa, rad inside.
"""

from __future__ import annotations

import functools
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ..contact.model import ContactEvaluation, ContactFields, ContactParams, ElasticFoundation
from ..geometry.surface import FemurSurface, InlaySurface
from ..warp_runtime import launch_split, usable_cores
from .blocks import FlexibilityBlocks
from .elastic import ElasticInlay
from .lcp import solve_banded
from .mesh import back_points, extrude_columns, tray_normal
from .params import FEParams

__all__ = ["FiniteElementInlay"]


#: Threads that solve the increments' contact problems of an evaluation (``_solve_rows``), at least
#: ``_ROWS_PER_THREAD`` increments each (the sequential start evaluates one increment at a time).
_THREADS = min(8, usable_cores())
_ROWS_PER_THREAD = 8


@functools.cache
def _blas():
    """The process's BLAS thread pools (looked up once: a lookup reads the loaded libraries)."""
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


class FiniteElementInlay(ElasticFoundation):
    """Rigid femur on a finite-element inlay fixed on its back (see the module docstring).

    It shares the elastic foundation's femoral geometry on ``device`` (the ``wp.Mesh``, seed grid, face
    caches, pose frames, clearance bounds) and replaces the foundation law by the compliance of the inlay.
    ``inlay_mesh`` is the closed inlay (``trimesh.Trimesh``, tibial frame) whose back the columns of the
    mesh reach; without it the columns have the surface's thickness along the tibial axis.
    """

    def __init__(
        self,
        femur: FemurSurface,
        inlay: InlaySurface,
        params: ContactParams = ContactParams(),
        device: str = "cpu",
        *,
        inlay_mesh=None,
        fe: FEParams | None = None,
    ):
        self.fe = fe if fe is not None else getattr(params, "fe", FEParams())
        self._tray = tray_normal(inlay_mesh) if inlay_mesh is not None else np.array([0.0, 0.0, 1.0])
        self._back = back_points(inlay, inlay_mesh, self._tray, device)
        self._elastic = None
        self._fe_K = -1
        self._overlaps = False
        self.compliance_builds = 0
        super().__init__(femur, inlay, params, device)

    # -- state ---------------------------------------------------------------------------------------

    @property
    def device_newton(self):
        """Not offered: the contact problem of every increment is solved on the host, so the solver takes
        its host path (``hasattr(model, "device_newton")`` is False)."""
        raise AttributeError("the finite-element inlay is solved on the host")

    def set_inlay(self, inlay: InlaySurface, *, run: int = 0) -> None:
        """Use a new (worn, crept) surface; the compliance is recomputed once a node has moved more than
        ``recompute_depth_mm`` since it was computed. One run."""
        if run != 0:
            raise ValueError("the finite-element inlay has one run")
        super().set_inlay(inlay, run=0)
        old = self._elastic
        moved = np.inf if old is None or old.mesh.surface_nodes.size != inlay.node_count else None
        if moved is None:
            moved = float(np.abs(np.asarray(inlay.points) - self._fe_points).max())
        if moved > self.fe.recompute_depth_mm:
            self._build_elastic(inlay)
        self._active = {}
        # the contact solve's node set is the pairs the caches do not skip: a new surface starts afresh (as
        # every wear step did before the elastic foundation kept its caches), so a step repeats exactly
        # (the warm starts of the last step's contact problems would save nothing: tried). The cached
        # flexibility blocks stay (they hold the compliance, not a solution)
        self.reset()

    def _build_elastic(self, inlay: InlaySurface) -> None:
        mesh = extrude_columns(inlay.points, inlay.triangles, self._back, self._tray, self.fe)
        p = self.params
        self._elastic = ElasticInlay(
            mesh, p.elastic_modulus_MPa, p.poisson_ratio, self.fe.volumetric, normals=np.asarray(inlay.normals)
        )
        self._fe_points = np.asarray(inlay.points).copy()
        self._fe_normals = np.asarray(inlay.normals).copy()
        self._fe_areas = np.asarray(inlay.areas).copy()
        self._fe_modulus = p.elastic_modulus_MPa
        S = self._elastic.flexibility()
        self._diag = np.diag(S).copy()
        # the largest upward deflection of each node under a unit force anywhere [mm/N] (>= 0): the lower
        # bound of its deflection that clears most nodes outside the band without their deflections
        self._lift = np.maximum((-S).max(axis=1), 0.0)
        self._blocks = FlexibilityBlocks(self._elastic.flexibility, inlay.node_count)
        self.compliance_builds += 1

    def set_params(self, params: ContactParams, *, run: int | None = None) -> None:
        """Change the contact parameters; a new Poisson's ratio rebuilds the stiffness, a new modulus
        rescales it. One run."""
        nu_changed = params.poisson_ratio != self.params.poisson_ratio
        super().set_params(params, run=run)
        if nu_changed:
            self._build_elastic(self.inlay)

    @property
    def elastic(self) -> ElasticInlay:
        """The finite-element model of the inlay (mesh, factorisation, compliance columns)."""
        return self._elastic

    @property
    def _modulus_ratio(self) -> float:
        """Flexibility at the current modulus over that at the modulus it was computed with (C ~ 1/E)."""
        return self._fe_modulus / self.params.elastic_modulus_MPa

    @property
    def _self_flexibility(self) -> np.ndarray:
        """Diagonal of the surface flexibility [mm/N] at the current modulus, (N,)."""
        return self._diag * self._modulus_ratio

    def flexibility(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """``S[rows][:, cols]`` of the surface flexibility [mm/N] at the current modulus."""
        S = self._elastic.flexibility(rows, cols)
        ratio = self._modulus_ratio
        return S if ratio == 1.0 else S * ratio

    def _block(self, k: int, nodes: np.ndarray) -> np.ndarray:
        """``S[nodes][:, nodes]`` [mm/N] at the current modulus for the contact problem of increment ``k``,
        from the blocks kept per increment (:class:`~warpwear.fe.blocks.FlexibilityBlocks`)."""
        sub = self._blocks(k, nodes)
        ratio = self._modulus_ratio
        return sub if ratio == 1.0 else sub * ratio

    def _fe_buffers(self, B: int) -> dict:
        import warp as wp

        from ..kernels.contact_funcs import vec6d

        key = ("fe", B)
        if key not in self._buffers:
            d, N = self.device, self.inlay.node_count
            self._buffers[key] = {
                "g": wp.zeros((B, N), dtype=wp.float64, device=d),
                "phi_q": wp.zeros((B, N), dtype=vec6d, device=d),
                "b": wp.zeros((B, N), dtype=vec6d, device=d),
                "normal": wp.zeros((B, N), dtype=wp.vec3d, device=d),
                "slip": wp.zeros((B, N), dtype=wp.vec3d, device=d),
                "bvh": wp.zeros(B, dtype=wp.float64, device=d),
                "force": wp.zeros((B, N), dtype=wp.float64, device=d),
                "tangent": wp.zeros((B, 72), dtype=wp.float64, device=d),
            }
        return self._buffers[key]

    # -- the contact problem of each increment -------------------------------------------------------

    def _pair_terms(self, poses: np.ndarray, poses_prev: np.ndarray, rows: np.ndarray, K: int):
        import warp as wp

        from ..kernels import contact_newton as kn
        from ..kernels.fe_contact import NO_CONTACT, fe_pair_terms

        self._foot_at = None  # the clearances change (ElasticFoundation.field_foot_points)

        if K != self._fe_K:
            self._active = {}  # warm starts of the contact problem, per increment of the cycle
            self._fe_K = K
        self.caches(K)
        buf = self._pack(poses, poses_prev, rows, 0)
        B, d = len(poses), self.device
        wp.launch(
            kn.advance_odometer,
            dim=B,
            inputs=[buf["batch"], self._reach, self._all_rows(B)],
            outputs=[self._last_pose, self._odometer],
            device=d,
        )
        wp.launch(kn.pose_frames, dim=B, inputs=[buf["batch"]], outputs=list(buf["frames"]), device=d)
        fb = self._fe_buffers(B)
        fb["g"].fill_(NO_CONTACT)
        fb["bvh"].zero_()
        a = self._node_arrays

        def arguments(r0, r1):  # the rows r0:r1: each row writes only its own entries (launch_split)
            f = [x[r0:r1] for x in buf["frames"]]
            inputs = [
                self._mesh.id,
                self._fverts,
                self._fnormals,
                self._ffaces,
                self._fadj,
                a["points"],
                a["normals"],
                f[0],
                f[1],
                f[2],
                f[4],
                f[5],
                self._grid_origin,
                self._grid_cell,
                self._grid_face,
                self._grid_dist,
                buf["batch"][r0:r1],
                self._odometer,
                self._params,
                float(self.params.search_radius_mm),
            ]
            outputs = [self._cache, self._clearance, self._odometer_at]
            outputs += [fb[name][r0:r1] for name in ("g", "phi_q", "b", "normal", "slip", "bvh")]
            return inputs, outputs

        # rows of distinct increments write distinct entries of the caches: their launch may be split
        distinct = len(np.unique(rows)) == len(rows)
        launch_split(fe_pair_terms, (B, self.inlay.node_count), arguments, d, split=distinct)
        return buf, fb

    def _solve_row(self, g: np.ndarray, k: int, tangent: bool = True):
        """Nodal normal forces (N,) [N] of one increment from its rigid penetrations (N,) [mm] (the nodes
        within the search radius of the femur; -1e30 elsewhere), with the contact solution and the nodes
        it was solved on (``tangent`` False: without the solve with the nodes in contact)."""
        N = len(g)
        near = np.flatnonzero(g > -1.0e29)
        force = np.zeros(N)
        if len(near) == 0:
            return force, None
        prev = self._active.get(k)

        def flexibility(rows, cols):  # the square block of the band from the increment's cached block
            if len(rows) == len(cols) and np.array_equal(rows, cols):
                return self._block(k, near[rows])
            return self.flexibility(near[rows], near[cols])

        sol = solve_banded(
            flexibility,
            g[near],
            self._self_flexibility[near],
            self.params.contact_onset_mm,
            prev[near] if prev is not None else None,
            band_mm=self.fe.contact_band_mm,
            tol_mm=self.fe.lcp_tolerance_mm,
            lift=self._lift[near] * self._modulus_ratio,
            deflections=self._overlaps,
            tangent=tangent,
        )
        force[near] = sol.force_N
        self._active[k] = force  # the warm start of this increment's next solve
        return force, {"sol": sol, "near": near}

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
        """As :meth:`ElasticFoundation.evaluate`, with the finite-element contact problem per increment
        (one run)."""
        poses = np.asarray(poses, dtype=np.float64)
        B, N = len(poses), self.inlay.node_count
        K = B if cycle_increments is None else int(cycle_increments)
        rows = np.arange(B) if rows is None else np.asarray(rows, dtype=np.int64)
        buf, fb = self._pair_terms(poses, np.asarray(poses_prev, dtype=np.float64), rows, K)
        g = fb["g"].numpy()
        phi_q = fb["phi_q"].numpy()
        bdir = fb["b"].numpy()
        force = np.zeros((B, N))
        Q = np.zeros((B, 6))
        Dc = np.zeros((B, 6, 6))
        stats = np.zeros((B, 4))
        self._last = {"force": force, "overlap": np.full((B, N), -1.0e3)}
        with _blas().limit(limits=1, user_api="blas"):  # small dense solves: one BLAS thread is fastest
            self._solve_rows(g, phi_q, bdir, rows, jacobian, force, Q, Dc, stats)
        D = L = None
        if jacobian:
            D, L = self._geometric_tangent(buf, fb, force)
            D = D + Dc
        return ContactEvaluation(
            Q=Q,
            D=D,
            L=L,
            normal_force_N=stats[:, 0],
            edge_force_N=stats[:, 1],
            contact_nodes=stats[:, 2].astype(np.int64),
            max_strain=stats[:, 3],
            bvh_queries=fb["bvh"].numpy().astype(np.int64),
        )

    def _solve_rows(self, g, phi_q, bdir, rows, jacobian, force, Q, Dc, stats) -> None:
        """The contact problem of every increment of a batch: forces, resultant, the force part of the
        tangent and the statistics, written into ``force``, ``Q``, ``Dc``, ``stats``."""
        N = self.inlay.node_count
        edge = self.inlay.edge_distance < self.params.edge_width_mm

        def one(r: int) -> None:  # an increment's problem touches only its own rows and caches
            f, lcp = self._solve_row(g[r], int(rows[r]), tangent=jacobian)
            force[r] = f
            Q[r] = f @ bdir[r]
            if lcp is None:
                return
            near, sol = lcp["near"], lcp["sol"]
            if self._overlaps:
                self._last["overlap"][r] = self._overlap(g[r], f, near, sol)
            on = np.zeros(N, dtype=bool)
            on[near[sol.active]] = True
            wn = np.zeros(N)
            wn[near] = sol.deflection_mm
            stats[r, :3] = (f.sum(), f[edge].sum(), on.sum())
            stats[r, 3] = float((wn[on] / self.inlay.thickness[on]).max()) if on.any() else 0.0
            if jacobian and lcp["sol"].solve_tangent is not None:
                # df_A/dq = -(D_A^-1 + S_AA)^-1 Phi_A: the condensed stiffness of the nodes in contact,
                # rounded at the onset as the forces are (warpwear.fe.lcp)
                A = near[sol.active]
                df = sol.solve_tangent(phi_q[r, A])
                Dc[r] = -bdir[r, A].T @ df

        # the increments' problems are independent: spread over the cores (the gathers and factorisations
        # release the GIL; a warm cycle and its fields about 14 % faster on two cores), each solved as it
        # would be alone, so the result is the same
        threads = min(_THREADS, len(g) // _ROWS_PER_THREAD)
        if threads > 1:
            with ThreadPoolExecutor(threads, thread_name_prefix="fe-contact") as pool:
                list(pool.map(one, range(len(g))))
        else:
            for r in range(len(g)):
                one(r)

    def _overlap(self, g: np.ndarray, f: np.ndarray, near: np.ndarray, sol) -> np.ndarray:
        """Deformed overlap of every node [mm]: in contact, the node's own flexibility times its force
        (how far inside the contact it lies, as the foundation's penetration ``p h / K``); outside, minus
        the gap left after deformation; -1e3 out of reach. It sets the contact fraction of the nodal area."""
        out = np.full(len(g), -1.0e3)
        out[near] = np.minimum(g[near] - sol.deflection_mm, 0.0)
        on = near[sol.active]
        out[on] = self._self_flexibility[on] * f[on]
        return out

    def _geometric_tangent(self, buf: dict, fb: dict, force: np.ndarray):
        from ..kernels.fe_contact import fe_pair_tangent

        B = len(force)
        fb["force"].assign(force)
        fb["tangent"].zero_()
        a = self._node_arrays

        def arguments(r0, r1):  # the rows r0:r1, each summed over its nodes in one thread's order
            inputs = [
                self._fverts,
                self._fnormals,
                self._ffaces,
                self._fadj,
                a["points"],
                a["normals"],
                *[x[r0:r1] for x in buf["frames"]],
                buf["batch"][r0:r1],
                self._cache,
                fb["force"][r0:r1],
                self._params,
            ]
            return inputs, [fb["tangent"][r0:r1]]

        launch_split(fe_pair_tangent, (B, self.inlay.node_count), arguments, self.device)
        t = fb["tangent"].numpy()
        return t[:, :36].reshape(B, 6, 6).copy(), t[:, 36:].reshape(B, 6, 6).copy()

    def creep_depth_coefficient(self, fields: ContactFields) -> np.ndarray:
        """Creep depth coefficient [mm MPa] of every articulating node from the inlay's stress under the
        cycle's time-averaged nodal contact loads (normal and friction): ``WearSimulation`` passes it to
        the creep kernel in place of the elastic foundation's column ``stress_factor * p * h`` (see
        :mod:`warpwear.fe.creep`)."""
        from .creep import creep_depth_coefficient

        mean = (np.asarray(fields.normal_force_N) + np.asarray(fields.friction_force_N)).mean(axis=0)
        loads = np.zeros((self._elastic.mesh.node_count, 3))
        loads[self._elastic.mesh.surface_nodes] = mean
        # neither the stress under given loads nor the displacement an eigenstrain leaves depends on E
        c, self.last_von_mises_MPa = creep_depth_coefficient(self._elastic, loads, self._fe_normals)
        return c

    # -- fields --------------------------------------------------------------------------------------

    def _pair_fields(self, force, pen, normal, slip, bdir):
        """Contact fraction (K, N), normal and friction forces on the inlay (K, N, 3) [N] and generalised
        forces (K, N, 6) from the nodal forces, deformed overlaps, femoral normals, sliding and force
        directions of every pair, computed on the pairs within reach (the fraction) and in contact (the
        forces) only: elsewhere they are zero."""
        K, N = force.shape
        frac = np.zeros((K, N))
        k, i = np.nonzero(pen > -1.0e3)
        # the contact fraction of the nodal cell as the elastic foundation's (a straight contact edge
        # across a square cell of side sqrt(A), the overlap changing at the rate of its tangential gradient)
        n_in = self.inlay.normals[i]
        nrm = normal[k, i]
        tg = nrm - (nrm * n_in).sum(axis=1, keepdims=True) * n_in
        rate = np.linalg.norm(tg, axis=1) * np.sqrt(self.inlay.areas[i])
        p = pen[k, i]
        with np.errstate(divide="ignore", invalid="ignore"):
            frac[k, i] = np.where(rate > 1e-12, np.clip(0.5 + p / rate, 0.0, 1.0), (p > 0).astype(float))
        fn, ff, gen = np.zeros((K, N, 3)), np.zeros((K, N, 3)), np.zeros((K, N, 6))
        k, i = np.nonzero(force > 0)
        f = force[k, i]
        fn[k, i] = f[:, None] * normal[k, i]
        # regularised Coulomb friction on the inlay along the sliding, as the kernels' (mu f / m) u
        eps = self.params.friction_transition_velocity_mm_per_s * self.time_step_s
        u = slip[k, i]
        ff[k, i] = (self.params.friction_coefficient * f / np.sqrt((u * u).sum(axis=1) + eps * eps))[:, None] * u
        gen[k, i] = f[:, None] * bdir[k, i]
        return frac, fn, ff, gen

    def fields(self, poses: np.ndarray, poses_prev: np.ndarray, *, run: int = 0) -> ContactFields:
        """Per-node fields at ``poses`` (K, 6): the finite-element pressure and contact fraction, the
        forces, sliding and generalised forces as the elastic foundation reports them (one run)."""
        import warp as wp

        poses = np.asarray(poses, dtype=np.float64)
        poses_prev = np.asarray(poses_prev, dtype=np.float64)
        K = len(poses)
        # forces and geometry of every pair, visited whatever the caches skip, and the deformed overlaps
        # (the deflections of every node near the femur, which the equilibrium's evaluations skip)
        self.reset()
        self._overlaps = True
        try:
            self.evaluate(poses, poses_prev, jacobian=False)
        finally:
            self._overlaps = False
        fb = self._fe_buffers(K)
        force = self._last["force"]
        normal = fb["normal"].numpy()
        slip = fb["slip"].numpy()
        pen = self._last["overlap"]
        frac, fn, ff, gen = self._pair_fields(force, pen, normal, slip, fb["b"].numpy())
        face, bary = self.foot_points(poses)
        d = self.device

        def dev(x, dtype):  # on the CPU the arrays made here are taken as they are (no copy)
            return wp.array(np.ascontiguousarray(x), dtype=dtype, device=d, copy=False)

        from ..kernels.contact_funcs import vec6d

        return ContactFields(
            penetration_mm=dev(pen, wp.float64),
            pressure_MPa=dev(force / self.inlay.areas[None], wp.float64),
            contact_fraction=dev(frac, wp.float64),
            normal_force_N=dev(fn, wp.vec3d),
            friction_force_N=dev(ff, wp.vec3d),
            slip_mm=dev(slip, wp.vec3d),
            generalized_force=dev(gen, vec6d),
            face=face,
            bary=bary,
        )
