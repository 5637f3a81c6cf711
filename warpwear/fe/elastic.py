"""Linear elasticity of the tetrahedral inlay: assembly, one sparse factorisation, surface compliance, stress.

Stiffness. Linear tetrahedra (constant strain) split the elasticity tensor into its deviatoric part,
integrated per element, and its volumetric part. With ``volumetric = "element"`` the volumetric part is
integrated per element too: the plain constant-strain tetrahedron, which locks volumetrically as nu
approaches 1/2 (at the nu = 0.46 of UHMWPE it is markedly too stiff under a confined contact). With
``volumetric = "nodal"`` (default) the volumetric strain is averaged over the elements around each node
(the average-nodal-pressure tetrahedron of Bonet & Burton, Commun. Numer. Meth. Engng 14, 1998): the
volumetric energy is ``1/2 sum_a kappa V_a theta_a^2`` with the nodal volume ``V_a`` (a quarter of each
element around ``a``) and ``theta_a = sum_e (V_e / 4) div u_e / V_a``, which removes the locking of the
linear tetrahedron. It is solved in mixed form, the nodal pressures as unknowns beside the displacements.

Flexibility. The contact needs the normal displacement of articulating node ``i`` (into the inlay) under a
unit normal force into the inlay at node ``j``: ``S_ij = n_i . u_i`` with the load ``-n_j`` at node ``j``
[mm/N], symmetric by Betti's reciprocal theorem (the compliance per unit pressure is ``S_ij A_j``). It is
condensed once per mesh, from the factorisation itself: the displacements of the articulating nodes are
expressed in their (normal, tangent, tangent) frames and the normal ones eliminated last, so that the
factor ends in the Schur complement of the rest of the inlay on them, whose inverse is ``S`` (static
condensation, Guyan, AIAA J 3, 1965). The order of elimination is a nested dissection of the mesh
(:mod:`warpwear.fe.ordering`).

Units: mm, N, MPa.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..errors import ConfigError
from .mesh import TetMesh

__all__ = ["ElasticInlay", "shape_gradients", "lame"]


def lame(elastic_modulus_MPa: float, poisson_ratio: float) -> tuple[float, float]:
    """(bulk modulus kappa, shear modulus mu) [MPa]; a clear error for nu outside [0, 0.5)."""
    nu = float(poisson_ratio)
    if not (0.0 <= nu < 0.5):
        raise ConfigError(
            f"[contact] poisson_ratio = {nu}: the finite-element inlay needs 0 <= nu < 0.5 (nu = 0.5 is "
            "incompressible, which linear displacement elements cannot represent)"
        )
    E = float(elastic_modulus_MPa)
    return E / (3.0 * (1.0 - 2.0 * nu)), E / (2.0 * (1.0 + nu))


def shape_gradients(points: np.ndarray, tets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gradients of the four linear shape functions of every tetrahedron (M, 4, 3) [1/mm] and volumes (M,)."""
    x = points[tets]
    D = x[:, 1:] - x[:, :1]  # (M, 3, 3), rows: edges from vertex 0
    inv = np.linalg.inv(D)  # grad of local coordinate a = column a of D^-1
    g = np.empty((len(tets), 4, 3))
    g[:, 1:] = np.transpose(inv, (0, 2, 1))
    g[:, 0] = -g[:, 1:].sum(axis=1)
    return g, np.linalg.det(D) / 6.0


def _surface_frames(mesh: TetMesh, normals: np.ndarray, unknowns: int, fixed: np.ndarray) -> sp.csr_matrix:
    """Orthogonal change of unknowns ``u = T u'`` (unknowns, unknowns): at articulating node i the
    displacement in (n_i, t1, t2) with n_i its outward normal, everything else unchanged."""
    n = np.asarray(normals, dtype=np.float64)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    surf = mesh.surface_nodes
    if fixed[(surf[:, None] * 3 + np.arange(3)).reshape(-1)].any():
        raise ValueError("an articulating node has a fixed displacement: its normal cannot be condensed")
    helper = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = np.cross(n, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    R = np.stack([n, t1, np.cross(n, t1)], axis=2)  # columns: the local axes, (N, 3, 3)
    rows = (surf[:, None, None] * 3 + np.arange(3)[None, :, None]).repeat(3, axis=2)
    cols = (surf[:, None, None] * 3 + np.arange(3)[None, None, :]).repeat(3, axis=1)
    rest = np.setdiff1d(np.arange(unknowns), (surf[:, None] * 3 + np.arange(3)).reshape(-1))
    return sp.csr_matrix(
        (
            np.concatenate([R.reshape(-1), np.ones(len(rest))]),
            (np.concatenate([rows.reshape(-1), rest]), np.concatenate([cols.reshape(-1), rest])),
        ),
        shape=(unknowns, unknowns),
    )


def _trailing_block(factor: sp.spmatrix, N: int) -> np.ndarray:
    """The last ``N`` rows and columns of a sparse factor, dense (N, N)."""
    n = factor.shape[0]
    return factor[n - N :, n - N :].toarray()


def _strain_matrix(g: np.ndarray) -> np.ndarray:
    """B (M, 6, 12): Voigt strain (xx, yy, zz, yz, xz, xy; engineering shears) from nodal displacements."""
    M = len(g)
    B = np.zeros((M, 6, 4, 3))
    for i in range(3):
        B[:, i, :, i] = g[:, :, i]
    for r, (i, j) in zip((3, 4, 5), ((1, 2), (0, 2), (0, 1)), strict=True):
        B[:, r, :, i] = g[:, :, j]
        B[:, r, :, j] = g[:, :, i]
    return B.reshape(M, 6, 12)


_M = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])
#: Deviatoric projector in Voigt notation with engineering shears: 2 mu P_dev maps strain to deviatoric stress.
_P_DEV = np.diag([1.0, 1.0, 1.0, 0.5, 0.5, 0.5]) - np.outer(_M, _M) / 3.0


class ElasticInlay:
    """The inlay's stiffness, its factorisation (fixed back), and what is solved with it."""

    def __init__(
        self,
        mesh: TetMesh,
        elastic_modulus_MPa: float,
        poisson_ratio: float,
        volumetric: str = "nodal",
        *,
        fixed_dofs: np.ndarray | None = None,
        normals: np.ndarray | None = None,
    ):
        """``fixed_dofs``: displacement components held at zero (node * 3 + axis); default every
        component of ``mesh.fixed_nodes`` (the back bonded to the tray). ``normals`` (N, 3): outward unit
        normals of the articulating nodes; with them the surface flexibility is condensed once."""
        from scipy.sparse.linalg import splu

        self.mesh = mesh
        self.kappa, self.mu = lame(elastic_modulus_MPa, poisson_ratio)
        self.volumetric = volumetric
        g, vol = shape_gradients(mesh.points, mesh.tets)
        self._B = _strain_matrix(g)
        self._vol = vol
        P = mesh.node_count
        self.dofs = (mesh.tets[:, :, None] * 3 + np.arange(3)).reshape(-1, 12)
        # deviatoric part, element by element
        Ddev = 2.0 * self.mu * _P_DEV
        Ke = np.einsum("m,mai,ab,mbj->mij", vol, self._B, Ddev, self._B, optimize=True)
        K = self._sum_elements(Ke, 3 * P)
        # volumetric part: element divergence rows d_e (M, 12)
        div = np.einsum("a,mai->mi", _M, self._B)
        self._nodal_volume = np.bincount(mesh.tets.reshape(-1), weights=np.repeat(vol / 4.0, 4), minlength=P)
        fixed = np.zeros(3 * P, dtype=bool)
        if fixed_dofs is None:
            fixed_dofs = (mesh.fixed_nodes[:, None] * 3 + np.arange(3)).reshape(-1)
        fixed[np.asarray(fixed_dofs, dtype=np.int64)] = True
        if volumetric == "element":
            K = K + self._sum_elements(self.kappa * vol[:, None, None] * div[:, :, None] * div[:, None, :], 3 * P)
            self._theta = None
        else:
            # A[a, dof] = sum over the elements e around node a of V_e / 4 (div u_e)[dof]
            rows = np.repeat(mesh.tets, 12, axis=1).reshape(-1)
            cols = np.tile(self.dofs, (1, 4)).reshape(-1)
            vals = np.broadcast_to((vol / 4.0)[:, None, None] * div[:, None, :], (len(vol), 4, 12)).reshape(-1)
            A = sp.csr_matrix((vals, (rows, cols)), shape=(P, 3 * P))
            self._theta = sp.diags(1.0 / self._nodal_volume) @ A  # nodal volumetric strain from displacements
            # mixed form with the nodal pressures pi = kappa theta as unknowns: [[K_dev, A^T], [A, -V / kappa]]
            # is quasi-definite (LDL^T exists in any symmetric order) and keeps the one-ring stencil that
            # eliminating pi, K_dev + A^T (kappa / V) A, would widen to two rings (and the fill with it)
            K = sp.bmat([[K, A.T], [A, sp.diags(-self._nodal_volume / self.kappa)]], format="csr")
            fixed = np.concatenate([fixed, np.zeros(P, dtype=bool)])
        self._unknowns = K.shape[0]
        self._frames = None if normals is None else _surface_frames(mesh, normals, self._unknowns, fixed)
        if self._frames is not None:
            K = self._frames.T @ K @ self._frames  # surface nodes' unknowns in (normal, tangent, tangent)
        self.free = self._elimination_order(fixed, condense=self._frames is not None)
        Kff = K.tocsr()[self.free][:, self.free].tocsc()
        # symmetric (quasi-)definite: factorised in the nested-dissection order as given (no pivoting)
        self._lu = splu(Kff, permc_spec="NATURAL", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
        self._flexibility = None if self._frames is None else self._condensed_flexibility(len(normals))

    def _elimination_order(self, fixed: np.ndarray, condense: bool) -> np.ndarray:
        """The free unknowns in their order of elimination: the nodes in nested-dissection order
        (:mod:`warpwear.fe.ordering`), each node's displacements and nodal pressure together; with
        ``condense``, the normal displacements of the articulating nodes last, in node order."""
        from .ordering import nested_dissection

        P = self.mesh.node_count
        nodes = nested_dissection(self.mesh.points, self.mesh.tets)
        per_node = 4 if self._unknowns > 3 * P else 3
        unknowns = np.concatenate([nodes[:, None] * 3 + np.arange(3), 3 * P + nodes[:, None]], axis=1)
        unknowns = unknowns[:, :per_node].reshape(-1)
        unknowns = unknowns[~fixed[unknowns]]
        if not condense:
            return unknowns
        last = 3 * self.mesh.surface_nodes
        return np.concatenate([unknowns[~np.isin(unknowns, last)], last])

    def _condensed_flexibility(self, N: int) -> np.ndarray:
        """The flexibility of the articulating nodes (N, N) [mm/N] from the factorisation: with their
        normal displacements eliminated last, ``P K P^T = L U`` ends in the blocks ``L_tt U_tt``, the
        Schur complement of everything else on them (the inlay condensed to the surface normals: a
        stiffness [N/mm]), and ``S = (K^-1)_tt`` is its inverse: one factorisation gives the whole
        surface compliance."""
        from scipy.linalg import lapack

        n = len(self.free)
        t = np.arange(n - N, n)
        if not (np.array_equal(self._lu.perm_c[t], t) and np.array_equal(self._lu.perm_r[t], t)):
            raise RuntimeError("SuperLU moved the condensed unknowns: the surface flexibility cannot be read off")
        # K is symmetric positive definite and factorised without pivoting (natural order, no row
        # interchanges, symmetric mode), so U = D L^T up to rounding and the Schur complement
        # L_tt U_tt = U_tt^T D^-1 U_tt has the Cholesky factor D^-1/2 U_tt. Read from U alone: SuperLU
        # builds L afresh at every access (15 s at the default mesh), and the dense product and its
        # Cholesky factorisation (5 s) are not needed
        Utt = _trailing_block(self._lu.U, N)
        pivots = np.diag(Utt).copy()
        if not np.all(pivots > 0.0):
            raise RuntimeError("the condensed surface stiffness is not positive definite (a pivot <= 0)")
        lower = (Utt / np.sqrt(pivots)[:, None]).T  # Fortran order, as LAPACK works in place
        del Utt
        c, info = lapack.dpotri(lower, lower=1, overwrite_c=1)
        if info != 0:
            raise RuntimeError(f"the condensed surface stiffness is not positive definite (LAPACK info {info})")
        # dpotri fills the lower triangle (the upper one holds the zeros of the factor): mirrored, S is
        # symmetric to the bit, and kept in C order, where a row is contiguous, as the contact solver's
        # gathers of rows want it
        diagonal = np.diag(c).copy()
        S = np.ascontiguousarray(c + c.T)
        S[np.diag_indices(N)] = diagonal
        return S

    def _sum_elements(self, Ke: np.ndarray, n: int) -> sp.csr_matrix:
        """Sparse sum of element matrices (M, 12, 12) at the element DOFs."""
        rows = np.repeat(self.dofs, 12, axis=1).reshape(-1)
        cols = np.tile(self.dofs, (1, 12)).reshape(-1)
        return sp.csr_matrix((Ke.reshape(-1), (rows, cols)), shape=(n, n))

    # -- solves --------------------------------------------------------------------------------------

    def solve(self, load_N: np.ndarray) -> np.ndarray:
        """Nodal displacements (P, 3) [mm] (or (P, 3, R) for R load cases) under nodal loads of the same
        shape [N]; the back is fixed."""
        P = self.mesh.node_count
        f = np.zeros((self._unknowns, int(np.prod(np.shape(load_N)[2:], dtype=int))))
        f[: 3 * P] = np.asarray(load_N, dtype=np.float64).reshape(3 * P, -1)
        if self._frames is not None:
            f = self._frames.T @ f
        z = np.zeros_like(f)
        z[self.free] = self._lu.solve(np.ascontiguousarray(f[self.free]))
        if self._frames is not None:
            z = self._frames @ z
        return z[: 3 * P].reshape(np.shape(load_N))

    def flexibility(self, rows: np.ndarray | None = None, cols: np.ndarray | None = None) -> np.ndarray:
        """``S[rows][:, cols]`` [mm/N] (default: all of it, (N, N)) of the surface flexibility: the normal
        displacement into the inlay of articulating node i under a unit normal force into the inlay at
        node j (symmetric, by Betti's reciprocal theorem), condensed once at construction (``normals``)."""
        if self._flexibility is None:
            raise ValueError("ElasticInlay(normals=...) condenses the surface flexibility; it was built without")
        S = self._flexibility
        if rows is None and cols is None:
            return S
        rows = np.arange(len(S)) if rows is None else np.asarray(rows)
        cols = np.arange(len(S)) if cols is None else np.asarray(cols)
        if len(rows) > len(cols):
            # S is symmetric to the bit (_condensed_flexibility mirrors its triangle): gather the fewer
            # whole rows, contiguous in memory, rather than a few scattered entries of every row
            return S[np.ix_(cols, rows)].T
        return S[np.ix_(rows, cols)]

    # -- stress --------------------------------------------------------------------------------------

    def stress(self, u: np.ndarray) -> np.ndarray:
        """Cauchy stress of every element (M, 6) [MPa] (Voigt xx, yy, zz, yz, xz, xy) from nodal
        displacements (P, 3) [mm]; with nodal volumetric strain the pressure is the average of the
        element's nodes."""
        ue = np.asarray(u).reshape(-1)[self.dofs]  # (M, 12)
        eps = np.einsum("mij,mj->mi", self._B, ue)
        sdev = 2.0 * self.mu * eps @ _P_DEV.T
        if self._theta is None:
            theta = eps[:, :3].sum(axis=1)
        else:
            theta = (self._theta @ np.asarray(u).reshape(-1))[self.mesh.tets].mean(axis=1)
        return sdev + self.kappa * theta[:, None] * _M[None]

    def eigenstrain_load(self, strain: np.ndarray) -> np.ndarray:
        """Nodal loads (P, 3) [N] equivalent to a deviatoric eigenstrain (M, 6) per element (Voigt,
        engineering shears): the displacement they cause is the one the eigenstrain leaves behind."""
        sigma = 2.0 * self.mu * np.asarray(strain) @ _P_DEV.T
        fe = np.einsum("m,mai,ma->mi", self._vol, self._B, sigma)
        out = np.bincount(self.dofs.reshape(-1), weights=fe.reshape(-1), minlength=3 * self.mesh.node_count)
        return out.reshape(-1, 3)

    @property
    def element_volumes(self) -> np.ndarray:
        return self._vol
