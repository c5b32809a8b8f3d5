"""Interactive shape edits with stress feedback (paper 004 §3, §6).

:class:`ShapeEditor` owns a tet mesh cut into :class:`~designs.shapeedit.domains.Domains`, the
supports and loads of a :class:`~torchfem.Elasticity` model, and the state of every domain
(scale along its axes, rotation, translation). An edit changes one domain; :meth:`analyse`
then re-evaluates only what the edit touched — the edited domain's stiffness from its closed
form, the blending domains around it from their new coordinates, the shared interface entries
— solves, and returns the von Mises stress at every vertex.

The solve keeps PARDISO's symbolic factorization for the whole session (the pattern never
changes) and factorizes each edited matrix (``solver="direct"``, the paper's way). With
``solver="reuse"`` the last numeric factorization preconditions conjugate gradients on the
edited matrix instead, falling back to a factorization after ``reuse_iterations`` steps: it
wins only for small edits (at 38k T10 cells a 1.3× thickening of the neck needed more than 30
steps, each a substitution and a product, more than one factorization costs).

Vertex stresses follow the paper (eq. 22): each cell's σ = C B u at its nodes, averaged over
the cells around a node. Loads given to the model are held as nodal forces of the unedited
shape (a given resultant, e.g. a measured force); the self-weight follows the edited volume.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch

from torchfem import Elasticity, Mesh
from torchfem.domain_stiffness import DomainStiffness
from torchfem.elements.isotropic import _lame
from torchfem.errors import ConvergenceError, TorchFEMError
from torchfem.linalg.backends import pcg
from torchfem.linalg.pardiso import PardisoCholesky
from torchfem.materials import Isotropic
from torchfem.quantities import von_mises

from .domains import Domains

__all__ = ["PLA", "Analysis", "ShapeEditor", "vertex_von_mises"]

#: Polylactic acid as the paper uses it: E = 2.3 GPa, ν = 0.35 (density 1300 kg/m³, limit 55 MPa)
PLA = Isotropic(2.3e9, 0.35)
PLA_DENSITY = 1300.0
PLA_LIMIT = 55e6
GRAVITY = (0.0, 0.0, -9.8)

_T10_EDGES = ((0, 1), (1, 2), (0, 2), (0, 3), (1, 3), (2, 3))


@dataclass(frozen=True)
class Analysis:
    """The structure's response to the current shape.

    Attributes
    ----------
    displacements : (n_nodes, 3) in model units.
    von_mises : (n_nodes,) vertex von Mises stress (cell stresses averaged at each node).
    max_von_mises : the largest over the monitored vertices.
    argmax : the vertex where it occurs.
    seconds : wall time of the steps: ``assembly``, ``solve``, ``stress``.
    solver : ``"factor"`` (a new numeric factorization) or ``"reuse"`` (CG preconditioned by
        the last one), with ``iterations`` its CG steps (0 for ``"factor"``).
    """

    displacements: torch.Tensor
    von_mises: torch.Tensor
    max_von_mises: float
    argmax: int
    seconds: dict = field(default_factory=dict)
    solver: str = "factor"
    iterations: int = 0


@dataclass(frozen=True)
class _State:
    scales: torch.Tensor  # (n_domains, 3)
    rotations: torch.Tensor  # (n_domains, 3, 3)
    translations: torch.Tensor  # (n_domains, 3)


def vertex_von_mises(mesh, u: torch.Tensor, material, nodes=None) -> torch.Tensor:
    """Von Mises stress (n_nodes,) at the vertices: σ = C B u of every cell at its own nodes,
    averaged over the cells that share a node (the paper's eq. 22); ``u`` (n_nodes, 3),
    ``nodes`` the coordinates (the mesh's by default). Differentiable in ``u`` and ``nodes``."""
    nodes = mesh.nodes if nodes is None else nodes
    stress = _cell_node_stress(mesh.element, nodes[mesh.cells], u[mesh.cells], material)
    idx = mesh.cells.reshape(-1)
    total = stress.new_zeros(mesh.n_nodes, 6).index_add(0, idx, stress.reshape(-1, 6))
    count = torch.bincount(idx, minlength=mesh.n_nodes).to(stress)
    return von_mises(total / count[:, None])


def _cell_node_stress(element, coords, ue, material) -> torch.Tensor:
    """Voigt stress (n_cells, k, 6) of each cell at its own nodes."""
    lam, mu = _lame(material)
    g, _, _ = element.gradients(coords, points=element.ref_nodes)  # (c, k, k, 3)
    grad_u = torch.einsum("cqai,caj->cqji", g, ue)  # ∂u_j/∂x_i at node q
    eps = 0.5 * (grad_u + grad_u.transpose(-1, -2))
    tr = eps.diagonal(dim1=-2, dim2=-1).sum(-1)
    sig = 2 * mu * eps
    sig = sig + lam * tr[..., None, None] * torch.eye(3, dtype=eps.dtype)
    return torch.stack(
        [
            sig[..., 0, 0],
            sig[..., 1, 1],
            sig[..., 2, 2],
            sig[..., 1, 2],
            sig[..., 0, 2],
            sig[..., 0, 1],
        ],
        -1,
    )


def _node_volumes(mesh, cells: torch.Tensor, nodes: torch.Tensor) -> torch.Tensor:
    """∫ N_a dV of ``cells`` on coordinates ``nodes``, summed per node (n_nodes,)."""
    el = mesh.element
    pts, wts = el.rule(el.mass_degree)
    N = torch.as_tensor(el.shape(pts), dtype=nodes.dtype)  # (q, k)
    _, _, detJ = el.gradients(nodes[cells], points=pts)
    per = torch.einsum("qa,cq,q->ca", N, detJ, torch.as_tensor(wts, dtype=nodes.dtype))
    return nodes.new_zeros(mesh.n_nodes).index_add(0, cells.reshape(-1), per.reshape(-1))


def _first_occurrence(index: torch.Tensor):
    """Unique values of ``index`` and the position of each one's first occurrence."""
    values, inverse = torch.unique(index, return_inverse=True)
    first = torch.full((len(values),), len(index), dtype=torch.long)
    first = first.scatter_reduce(0, inverse, torch.arange(len(index)), reduce="amin")
    return values, first


def _rotation(rotation) -> torch.Tensor:
    R = torch.as_tensor(np.asarray(rotation, dtype=float))
    if R.shape == (3,):  # a rotation vector (axis × angle in radians)
        from scipy.spatial.transform import Rotation

        R = torch.as_tensor(Rotation.from_rotvec(R.numpy()).as_matrix())
    if R.shape != (3, 3) or not torch.allclose(R.T @ R, torch.eye(3, dtype=R.dtype), atol=1e-8):
        raise TorchFEMError("rotation must be a rotation vector (3,) or an orthonormal (3, 3)")
    if float(torch.linalg.det(R)) < 0:
        raise TorchFEMError("rotation must not mirror (determinant −1)")
    return R


class ShapeEditor:
    """Edit a tet mesh domain by domain and see its stress after each edit.

    Parameters
    ----------
    model : :class:`~torchfem.Elasticity` on a ``tetra10`` (or ``tetra``) mesh with an
        isotropic material, its supports (``fix``, zero displacements) and loads (one case).
    domains : the decomposition (:class:`Domains`) of ``model.mesh``.
    density : mass density for the self-weight (kg/m³ in SI units); 0 for none.
    gravity : gravitational acceleration vector (3,).
    monitor : (n_nodes,) bool mask of the vertices whose stress counts (for the maximum and
        the optimizer), or ``"auto"``: all but the nodes of cells that touch a support or a
        loaded node, where the continuum stress is singular and the mesh decides the value.
    solver : ``"direct"`` (default: factorize each edited matrix) or ``"reuse"`` (see the
        module notes).
    reuse_iterations : CG steps after which ``"reuse"`` factorizes afresh.

    Examples
    --------
    >>> from torchfem import Elasticity, Grid
    >>> from torchfem.mesh_tools import hex_to_tetra
    >>> mesh = hex_to_tetra(Grid((6, 1, 1), cell_size=0.01), order=2)
    >>> model = Elasticity(mesh, PLA).fix(where=lambda x: x[:, 0] < 1e-9)
    >>> _ = model.add_force(where=lambda x: x[:, 0] > 0.06 - 1e-9, force=[0, 0, -1.0], total=True)
    >>> domains = Domains.from_planes(mesh, [([0.03, 0, 0], [1, 0, 0])], blend=0.02)
    >>> editor = ShapeEditor(model, domains, density=0)
    >>> before = editor.analyse().max_von_mises
    >>> editor.scale("part0", [1, 1.5, 1.5])
    >>> editor.analyse().max_von_mises < before
    True
    """

    def __init__(
        self,
        model: Elasticity,
        domains: Domains,
        *,
        density: float = PLA_DENSITY,
        gravity=GRAVITY,
        monitor="auto",
        solver: str = "direct",
        reuse_iterations: int = 30,
    ):
        mesh = model.mesh
        if mesh.cell_type not in ("tetra10", "tetra"):
            raise TorchFEMError(f"ShapeEditor needs a tetra10 or tetra mesh, got {mesh.cell_type}")
        if not isinstance(model.material, Isotropic):
            raise TorchFEMError("ShapeEditor needs an isotropic material (the closed form is)")
        if model.prescribed_displacements() is not None:
            raise TorchFEMError("ShapeEditor supports zero supports only (fix without value=)")
        if domains.labels.shape != (mesh.n_cells,):
            raise TorchFEMError("domains were built for another mesh (label count differs)")
        if solver not in ("reuse", "direct"):
            raise TorchFEMError(f"solver must be 'reuse' or 'direct', got {solver!r}")
        if density < 0:
            raise TorchFEMError(f"density must be >= 0, got {density}")
        model.check_constraints_once()
        self.model, self.mesh, self.domains = model, mesh.to(dtype=torch.float64), domains
        self.material = model.material
        self.density = float(density)
        self.gravity = torch.as_tensor(gravity, dtype=torch.float64).reshape(3)
        self.solver, self.reuse_iterations = solver, int(reuse_iterations)
        forces = model.load_vector()
        if forces.shape[0] != 1:
            raise TorchFEMError(f"ShapeEditor takes one load case, the model has {forces.shape[0]}")
        self.loads = forces[0].detach().to(torch.float64)
        self.free = ~model.fixed
        self.x0 = self.mesh.nodes.detach().clone()
        labels = torch.as_tensor(domains.labels)
        self.stiffness = DomainStiffness(
            self.mesh, self.material, labels, frames=torch.as_tensor(domains.axes), free=self.free
        )
        self._origins = torch.as_tensor(domains.origins, dtype=torch.float64)
        self._axes = torch.as_tensor(domains.axes, dtype=torch.float64)
        self._domain_nodes = [self.stiffness.domain_nodes(d) for d in range(domains.n_domains)]
        self._blend = self._blend_weights()
        self._node_volume0 = [self._node_volumes(d, self.x0) for d in range(domains.n_domains)]
        self.monitor = self._monitor(monitor)
        n = domains.n_domains
        self.state = _State(
            torch.ones(n, 3, dtype=torch.float64),
            torch.eye(3, dtype=torch.float64).repeat(n, 1, 1),
            torch.zeros(n, 3, dtype=torch.float64),
        )
        self._history: list[tuple[_State, set]] = []
        self._dirty: set[int] | None = None  # None: assemble everything
        self._chol = PardisoCholesky(self.stiffness.indptr, self.stiffness.indices)
        self._factored = None  # the values the factorization holds
        self._u = None
        self.factorizations = 0

    # ------------------------------------------------------------------ set-up
    def _blend_weights(self) -> dict[int, dict]:
        """Per blending domain: its corner nodes, their harmonic weights per touching R domain
        (1 on that interface, 0 on the others), and its mid-edge nodes with their edge ends."""
        import scipy.sparse as sp
        from scipy.sparse.linalg import spsolve

        out = {}
        kinds = self.domains.kinds
        cells_all = self.mesh.cells
        for f, kind in enumerate(kinds):
            if kind != "F":
                continue
            cells = cells_all[self.stiffness.cells_of(f)]
            corners = torch.unique(cells[:, :4])
            local = torch.full((self.mesh.n_nodes,), -1, dtype=torch.long)
            local[corners] = torch.arange(len(corners))
            touching = [
                d
                for d in self.domains.scalable()
                if bool(torch.isin(corners, self._domain_nodes[d]).any())
            ]
            weights = {}
            if touching:
                # graph Laplacian on the domain's corner edges
                e = cells[:, :4][:, [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]].reshape(-1, 2)
                a, b = local[e[:, 0]].numpy(), local[e[:, 1]].numpy()
                n = len(corners)
                W = sp.csr_matrix((np.ones(len(a)), (a, b)), shape=(n, n))
                W = ((W + W.T) > 0).astype(float)
                L = (sp.diags(np.asarray(W.sum(1)).ravel()) - W).tocsr()
                on = {d: torch.isin(corners, self._domain_nodes[d]).numpy() for d in touching}
                fixed = np.any(np.stack(list(on.values())), 0)
                inner = ~fixed
                for d in touching:
                    w = on[d].astype(float)
                    if inner.any():
                        rhs = -L[inner][:, fixed] @ w[fixed]
                        w[inner] = spsolve(L[inner][:, inner].tocsc(), rhs)
                    weights[d] = torch.as_tensor(w)
            mids = ends = None
            if self.mesh.cell_type == "tetra10":
                mids = cells[:, 4:].reshape(-1)
                ends = cells[:, torch.tensor(_T10_EDGES)].reshape(-1, 2)
                # each mid node once: index_copy's gradient is wrong for repeated indices
                mids, first = _first_occurrence(mids)
                ends = ends[first]
            out[f] = {"corners": corners, "weights": weights, "mids": mids, "ends": ends}
        return out

    def _node_volumes(self, d: int, nodes: torch.Tensor) -> torch.Tensor:
        """∫ N_a dV of domain d's cells, summed per node (n_nodes,): the self-weight lumping."""
        return _node_volumes(self.mesh, self.mesh.cells[self.stiffness.cells_of(d)], nodes)

    def _monitor(self, monitor) -> torch.Tensor:
        if isinstance(monitor, str):
            if monitor != "auto":
                raise TorchFEMError(f"monitor must be 'auto' or a node mask, got {monitor!r}")
            fixed = self.model.fixed.view(-1, 3).any(1)
            loaded = (self.loads.view(-1, 3) != 0).any(1)
            special = fixed | loaded
            touching = special[self.mesh.cells].any(1)
            mask = torch.ones(self.mesh.n_nodes, dtype=torch.bool)
            mask[self.mesh.cells[touching].reshape(-1)] = False
            return mask
        mask = torch.as_tensor(monitor, dtype=torch.bool)
        if mask.shape != (self.mesh.n_nodes,):
            raise TorchFEMError(f"monitor must be a ({self.mesh.n_nodes},) bool mask")
        return mask

    # ------------------------------------------------------------------ edits
    def _edit(self, domain, what: str, value) -> int:
        d = self.domains.index(domain)
        if self.domains.kinds[d] != "R":
            raise TorchFEMError(
                f"domain {self.domains.names[d]!r} blends between its neighbours; edit the "
                "scalable domains around it"
            )
        st = self.state
        scales, rotations, translations = (
            st.scales.clone(),
            st.rotations.clone(),
            st.translations.clone(),
        )
        if what == "scale":
            s = torch.as_tensor(np.asarray(value, dtype=float)).reshape(-1)
            if s.shape == (2,):
                s = torch.cat([s.new_ones(1), s])
            if s.shape != (3,) or not bool((s > 0).all()) or not bool(torch.isfinite(s).all()):
                raise TorchFEMError(
                    "scale factors must be 3 (or 2 for the cross-section) positive numbers, "
                    f"got {value}"
                )
            scales[d] = s
        elif what == "rotate":
            rotations[d] = _rotation(value)
        else:
            t = torch.as_tensor(np.asarray(value, dtype=float)).reshape(-1)
            if t.shape != (3,) or not bool(torch.isfinite(t).all()):
                raise TorchFEMError(f"translation must be 3 finite numbers, got {value}")
            translations[d] = t
        self._history.append((self.state, self._touched({d})))
        self.state = _State(scales, rotations, translations)
        self._mark({d})
        return d

    def scale(self, domain, factors) -> None:
        """Scale a scalable domain along its own axes by ``factors`` (3,) — or (2,) for the
        cross-section (axes 1, 2), keeping its length — relative to the original shape."""
        self._edit(domain, "scale", factors)

    def rotate(self, domain, rotation) -> None:
        """Turn a scalable domain about its origin by ``rotation`` (a rotation vector (3,) in
        radians, or a (3, 3) matrix), relative to the original shape."""
        self._edit(domain, "rotate", rotation)

    def translate(self, domain, offset) -> None:
        """Move a scalable domain by ``offset`` (3,) relative to the original shape."""
        self._edit(domain, "translate", offset)

    def set_scales(self, scales) -> None:
        """Set every domain's scale factors at once, (n_domains, 3) (blending rows ignored)."""
        s = torch.as_tensor(np.asarray(scales, dtype=float))
        if s.shape != self.state.scales.shape or not bool((s > 0).all()):
            raise TorchFEMError(f"scales must be positive, shape {tuple(self.state.scales.shape)}")
        changed = {
            d for d in self.domains.scalable() if not torch.equal(s[d], self.state.scales[d])
        }
        self._history.append((self.state, self._touched(changed)))
        self.state = _State(s.clone(), self.state.rotations, self.state.translations)
        self._mark(changed)

    def undo(self) -> None:
        """Go back one edit."""
        if not self._history:
            raise TorchFEMError("nothing to undo")
        state, touched = self._history.pop()
        self.state = state
        self._mark(touched)

    def reset(self) -> None:
        """Back to the original shape."""
        while self._history:
            self.undo()

    def _touched(self, domains: set[int]) -> set[int]:
        """The edited domains and the blending domains around them."""
        out = set(domains)
        for f, info in self._blend.items():
            if any(d in info["weights"] for d in domains):
                out.add(f)
        return out

    def _mark(self, domains: set[int]) -> None:
        if self._dirty is not None:
            self._dirty |= self._touched(domains)

    # ------------------------------------------------------------------ geometry
    def transform(self, d: int, x: torch.Tensor, state: _State | None = None, scales=None):
        """Positions of points ``x`` (n, 3) moved with scalable domain ``d``."""
        st = state or self.state
        s = st.scales[d] if scales is None else scales
        Q, o = self._axes[d], self._origins[d]
        local = (x - o) @ Q
        return o + st.translations[d] + (local * s) @ (st.rotations[d] @ Q).T

    def nodes(self, state: _State | None = None, scales=None) -> torch.Tensor:
        """Current node coordinates (n_nodes, 3); ``scales`` (n_domains, 3) may override the
        state's (a differentiable tensor: the coordinates are linear in it)."""
        st = state or self.state
        S = st.scales if scales is None else scales
        x = self.x0.clone()
        for d in self.domains.scalable():
            nodes = self._domain_nodes[d]
            x = x.index_copy(0, nodes, self.transform(d, self.x0[nodes], st, S[d]))
        for info in self._blend.values():
            corners, weights = info["corners"], info["weights"]
            if not weights:
                continue
            x0 = self.x0[corners]
            moved = x0 * (1 - sum(w for w in weights.values()))[:, None]
            for d, w in weights.items():
                moved = moved + w[:, None] * self.transform(d, x0, st, S[d])
            x = x.index_copy(0, corners, moved)
            if info["mids"] is not None:
                ends = info["ends"]
                x = x.index_copy(0, info["mids"], (x[ends[:, 0]] + x[ends[:, 1]]) / 2)
        return x

    def inverted_cells(self, scales=None, *, nodes=None) -> dict[str, int]:
        """Per blending domain, how many of its cells the current shape (or ``scales``, or
        the coordinates ``nodes``) inverts (non-positive volume at the corners); empty if none.
        Scalable domains cannot invert: their scales are positive."""
        x = self.nodes(scales=scales) if nodes is None else nodes
        out = {}
        for f in self._blend:
            corners = x[self.mesh.cells[self.stiffness.cells_of(f)][:, :4]]
            e = corners[:, 1:] - corners[:, :1]
            bad = int((torch.linalg.det(e) <= 0).sum())
            if bad:
                out[self.domains.names[f]] = bad
        return out

    def edited_mesh(self) -> Mesh:
        """The mesh with the current coordinates."""
        return Mesh(self.nodes(), self.mesh.cells, self.mesh.cell_type)

    def _gravity_forces(self, state: _State, x: torch.Tensor) -> torch.Tensor:
        if self.density == 0:
            return torch.zeros_like(self.loads)
        vol = x.new_zeros(self.mesh.n_nodes)
        for d in range(self.domains.n_domains):
            if self.domains.kinds[d] == "R":
                vol = vol + state.scales[d].prod() * self._node_volume0[d]
            else:
                vol = vol + self._node_volumes(d, x)
        return (self.density * vol[:, None] * self.gravity).reshape(-1)

    # ------------------------------------------------------------------ analysis
    def _assemble(self, x: torch.Tensor) -> torch.Tensor:
        st, ds = self.state, self.stiffness
        if self._dirty is None:
            override = {f: ds.domain_blocks(f, x, straight=True) for f in self._blend}
            values = ds.values(st.scales, st.rotations, override=override)
        else:
            override = {
                f: ds.domain_blocks(f, x, straight=True) for f in self._dirty if f in self._blend
            }
            values = ds.update(sorted(self._dirty), st.scales, st.rotations, override=override)
        self._dirty = set()
        return values

    def _solve(self, values: torch.Tensor, b: torch.Tensor, x0=None):
        """Solve K x = b, b (n_free,) or (n_free, k): by the kept factorization if it holds
        these values; else (``"reuse"``) CG preconditioned by it; else a new factorization.
        Returns (x, how, CG iterations)."""
        v = values.numpy()
        B = b[:, None] if b.dim() == 1 else b
        if self._factored is not None and np.array_equal(v, self._factored):
            x = torch.as_tensor(self._chol.solve(B.numpy())).reshape(B.shape)
            return (x[:, 0] if b.dim() == 1 else x), "factor", 0
        if self._factored is not None and self.solver == "reuse":
            A = self.stiffness.scipy_upper(values)
            diag = A.diagonal()

            def matvec(X):
                Xn = X.numpy()
                return torch.as_tensor(A @ Xn + A.T @ Xn - diag[:, None] * Xn)

            def precond(R):
                return torch.as_tensor(self._chol.solve(R.numpy()).reshape(R.shape))

            info = {}
            try:
                x = pcg(
                    matvec,
                    B,
                    precond,
                    rtol=1e-10,
                    max_iter=self.reuse_iterations,
                    x0=None if x0 is None else x0.reshape(B.shape),
                    info=info,
                )
                return (x[:, 0] if b.dim() == 1 else x), "reuse", int(info["iterations"])
            except ConvergenceError:  # not within reuse_iterations: factorize afresh
                pass
        self._chol.factor(v)
        self._factored = v.copy()
        self.factorizations += 1
        x = torch.as_tensor(self._chol.solve(B.numpy())).reshape(B.shape)
        return (x[:, 0] if b.dim() == 1 else x), "factor", 0

    def solve_many(self, B: torch.Tensor) -> torch.Tensor:
        """K⁻¹ B for right-hand sides B (n_free, k) on free dofs, with the current matrix (as
        assembled by the last :meth:`analyse`)."""
        return self._solve(self.stiffness._values, B)[0]

    def _replace_scales(self, scales: torch.Tensor) -> None:
        """Change the scales in place (no undo step: the optimizer's iterates)."""
        changed = {
            d for d in self.domains.scalable() if not torch.equal(scales[d], self.state.scales[d])
        }
        self.state = _State(scales.clone(), self.state.rotations, self.state.translations)
        self._mark(changed)

    def analyse(self) -> Analysis:
        """Stress of the current shape: local update of K, solve, vertex von Mises."""
        t0 = time.perf_counter()
        x = self.nodes()
        inverted = self.inverted_cells(nodes=x)
        if inverted:
            where = ", ".join(f"{n} cells in {d!r}" for d, n in inverted.items())
            raise TorchFEMError(
                f"this shape inverts {where}: the blend cannot bridge so different neighbours; "
                "undo the edit, scale less, or cut wider blending domains"
            )
        values = self._assemble(x)
        F = self.loads + self._gravity_forces(self.state, x)
        t1 = time.perf_counter()
        x0 = None if self._u is None else self._u[self.free]
        xf, solver, its = self._solve(values, F[self.free], x0)
        t2 = time.perf_counter()
        u = torch.zeros(self.mesh.n_dofs, dtype=torch.float64)
        u[self.free] = xf
        self._u = u
        u = u.view(-1, 3)
        vm = vertex_von_mises(self.mesh, u, self.material, x)
        masked = torch.where(self.monitor, vm, torch.zeros_like(vm))
        i = int(torch.argmax(masked))
        t3 = time.perf_counter()
        return Analysis(
            u,
            vm,
            float(vm[i]),
            i,
            {"assembly": t1 - t0, "solve": t2 - t1, "stress": t3 - t2},
            solver,
            its,
        )

    def check(self) -> Analysis:
        """The current shape analysed from scratch: a fresh mesh, full assembly and a direct
        solve through :class:`~torchfem.Elasticity` (no parametrization, no reuse)."""
        t0 = time.perf_counter()
        mesh = self.edited_mesh()
        model = Elasticity(mesh, self.material, backend="pardiso")
        model.fixed = self.model.fixed.clone()
        F = self.loads + self._gravity_forces_direct(mesh)
        sol = model.solve(forces=F)
        u = sol.u[0]
        vm = vertex_von_mises(mesh, u, self.material)
        masked = torch.where(self.monitor, vm, torch.zeros_like(vm))
        i = int(torch.argmax(masked))
        return Analysis(u, vm, float(vm[i]), i, {"total": time.perf_counter() - t0}, "fresh", 0)

    def error_estimate(self, analysis: Analysis | None = None, *, method: str = "projection",
                       correction: float = 1.5):  # fmt: skip
        """How far to trust the stress: the recovered-stress energy-norm error (paper §8,
        :func:`torchfem.error_estimate.energy_error`) of ``analysis`` (a fresh
        :meth:`analyse` by default) on the current shape. ``correction`` 1.5 is the paper's
        factor for quadratic tets (the projection alone recovers about half the true error of
        T10 cells; ``method="patch"``, SPR, about 0.9 of it with ``correction=1``)."""
        from torchfem.error_estimate import energy_error
        from torchfem.solution import Solution

        a = self.analyse() if analysis is None else analysis
        mesh = self.edited_mesh()
        model = Elasticity(mesh, self.material)
        u = a.displacements
        sol = Solution(u[None], torch.zeros_like(u)[None], model, None, None, None, None)
        return energy_error(sol, method=method, correction=correction)

    def _gravity_forces_direct(self, mesh: Mesh) -> torch.Tensor:
        if self.density == 0:
            return torch.zeros_like(self.loads)
        vol = _node_volumes(mesh, mesh.cells, mesh.nodes)
        return (self.density * vol[:, None] * self.gravity).reshape(-1)
