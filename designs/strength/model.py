"""The strength model of a hollowed closed surface (Musialski et al. 2016, §6.3).

The outer surface is fixed; the inner one is its offset by the wall field of an
:class:`~designs.mass.OffsetShell` (manifold harmonics, soft clamp). The wall between them is one
layer of Wedge15 elements (:class:`~designs.wedge_layer.WedgeLayer`), solved for linear static
elasticity with :class:`torchfem.Elasticity` whose node coordinates follow the design, so
displacements and stresses are differentiable in α through the adjoint of the solve.

J₂ = σ_vm²/3 is evaluated at every node of every element (15 per wedge) from the strains
ε = B(ξ_node) u_e, the element's own shape gradients at its nodes. The two properties of the
subspace method are φ = (m/m₀, f_J) with the penalty f_J = Σ_{J₂ > J_max} (J₂/κ² − (1 − ε))²
(their eq. 13, divided by κ⁴) and the objective f = ω₁ φ₀² + ω₂ φ₁ (eq. 14).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from torchfem import Elasticity, Mesh
from torchfem.elements import Tri6, Wedge15, isotropic_stiffness
from torchfem.errors import TorchFEMError
from torchfem.materials import Isotropic
from torchfem.quantities import von_mises

from ..mass.shell import OffsetShell
from ..wedge_layer import WedgeLayer
from .problem import Problem


class WallElasticity(Elasticity):
    """:class:`torchfem.Elasticity` whose element matrices for moved nodes come from the
    isotropic fast path (:func:`torchfem.elements.isotropic_stiffness`, equal to the generic
    ∫ Bᵀ C B dV and several times faster forward and backward): a shape design asks for them
    at every evaluation."""

    def element_stiffness(self, scale=None, *, C=None, nodes=None) -> torch.Tensor:
        if nodes is None or C is not None or scale is not None:
            return super().element_stiffness(scale, C=C, nodes=nodes)
        return isotropic_stiffness(self.mesh.element, self.mesh.cell_coords(nodes), self.material)


class StrengthModel:
    """Stresses, mass and the stress penalty of an offset shell, differentiable in α.

    Parameters
    ----------
    shell : the :class:`~designs.mass.OffsetShell` (model units) whose walls are designed.
    problem : the :class:`~designs.strength.Problem` (material, yield, load, support, unit).

    Attributes
    ----------
    layer : the wedge connectivity; elasticity : the :class:`torchfem.Elasticity` model (SI).
    support : (s,) clamped outer vertices; loaded : (l,) indices of the loaded outer triangles.
    ratio_max : 1 − ε, the largest valid J₂/κ².
    """

    def __init__(self, shell: OffsetShell, problem: Problem):
        self.shell, self.problem = shell, problem
        self.unit = float(problem.unit)
        n = len(shell.outer)
        self.layer = WedgeLayer(shell.faces.numpy(), n)
        self.element = Wedge15()
        x0 = self.nodes(shell.wall(torch.zeros(shell.n_params, dtype=torch.float64)))
        mesh = Mesh(x0.detach(), self.layer.cells, "wedge15")
        material = Isotropic(E=problem.E, nu=problem.nu, density=problem.density)
        self.elasticity = WallElasticity(mesh, material)
        self.support = self._support()
        self.elasticity.fix(self.layer.vertex_nodes(self.support))
        self.loaded = self._loaded_triangles()
        nodes, forces = self._load_vector()
        self.elasticity.add_force(nodes, force=forces)
        self.kappa2 = problem.kappa**2
        self.ratio_max = 1.0 - problem.epsilon
        self._C = self.elasticity.voigt()[0]
        self.elasticity.check_constraints_once()

    # ------------------------------------------------------------------ boundary conditions
    def _support(self) -> np.ndarray:
        V = self.shell.outer.numpy()
        p = self.problem
        if p.support_box is not None:
            lo, hi = np.array(p.support_box[:3]), np.array(p.support_box[3:])
            tol = 1e-9 * self.shell.size
            sel = np.flatnonzero(((V >= lo - tol) & (V <= hi + tol)).all(1))
            where = f"in support_box = {p.support_box}"
        else:
            z = V[:, 2]
            sel = np.flatnonzero(z <= z.min() + p.support_height * np.ptp(z) + 1e-9 * np.ptp(z))
            where = f"within support_height = {p.support_height} of the lowest one"
        if len(sel) < 3:
            raise TorchFEMError(
                f"the support clamps {len(sel)} outer vertices ({where}); it needs at least 3 "
                "to hold the shape"
            )
        return sel

    def _loaded_triangles(self) -> np.ndarray:
        V = self.shell.outer.numpy()
        F = self.shell.faces.numpy()
        p = self.problem
        if p.load_box is not None:
            lo, hi = np.array(p.load_box[:3]), np.array(p.load_box[3:])
            inside = ((V >= lo) & (V <= hi)).all(1)
            where = f"load_box = {p.load_box}"
        else:
            centre = V[np.argmax(V[:, 2])] if p.load_point is None else np.array(p.load_point)
            radius = 0.1 * self.shell.size if p.load_radius is None else p.load_radius
            inside = np.linalg.norm(V - centre, axis=1) <= radius
            where = f"load radius {radius:.4g} around {np.round(centre, 6).tolist()}"
        tri = np.flatnonzero(inside[F].all(1))
        if len(tri) == 0:
            raise TorchFEMError(
                f"no outer triangle lies wholly within the {where}: widen the load region"
            )
        return tri

    def _load_vector(self):
        """The force as a uniform traction over the loaded triangles: consistent nodal loads on
        their Tri6 faces (node indices (k,) sorted, forces (k, 3) N)."""
        faces = self.layer.top_faces()[torch.as_tensor(self.loaded)]
        x = self.elasticity.mesh.nodes[faces]  # (l, 6, 3) metres
        force = torch.tensor(self.problem.force, dtype=torch.float64)
        unit = Tri6().face_load(x, torch.ones(3, dtype=torch.float64))[..., 0].sum()  # area
        loads = Tri6().face_load(x, force / unit)  # (l, 6, 3)
        nodes, inverse = torch.unique(faces.reshape(-1), return_inverse=True)
        total = loads.new_zeros(len(nodes), 3).index_add_(0, inverse, loads.reshape(-1, 3))
        return nodes, total

    # ------------------------------------------------------------------ geometry
    def nodes(self, wall: torch.Tensor) -> torch.Tensor:
        """Wedge node coordinates (n_nodes, 3) in metres for a wall field (n,) in model units:
        inner surface = bottom, outer = top."""
        outer = self.shell.outer.to(wall)
        inner = outer - wall[:, None] * self.shell.normals.to(wall)
        return self.unit * self.layer.nodes(inner, outer)

    def surfaces(self, wall) -> tuple[np.ndarray, np.ndarray]:
        """Vertices (2n, 3) in model units and faces (2f, 3) of the hollow solid for a wall
        field (n,): the outer surface, then the inner one with faces into the cavity."""
        wall = torch.as_tensor(wall, dtype=torch.float64)
        outer = self.shell.outer.to(wall)
        inner = outer - wall[:, None] * self.shell.normals.to(wall)
        n = len(outer)
        F = self.shell.faces.numpy()
        return torch.cat([outer, inner]).numpy(), np.concatenate([F, F[:, [0, 2, 1]] + n])

    def folded(self, wall: torch.Tensor) -> int:
        """Inner triangles whose orientation flipped against their outer twin."""
        y = self.shell.outer.numpy()
        x = y - wall.detach().numpy()[:, None] * self.shell.normals.numpy()
        f = self.shell.faces.numpy()
        ni = np.cross(x[f[:, 1]] - x[f[:, 0]], x[f[:, 2]] - x[f[:, 0]])
        no = np.cross(y[f[:, 1]] - y[f[:, 0]], y[f[:, 2]] - y[f[:, 0]])
        return int(((ni * no).sum(1) <= 0).sum())

    # ------------------------------------------------------------------ physics
    def mass(self, wall: torch.Tensor) -> torch.Tensor:
        """Mass of the wall solid (kg), the wedges' volumes times the density."""
        x = self.nodes(wall)
        return self.problem.density * self.element.volume(x[self.layer.cells]).sum()

    def node_stress(self, wall: torch.Tensor) -> torch.Tensor:
        """Voigt stresses (n_cells, 15, 6) in Pa at every node of every wedge: σ = C ε with
        ε = sym ∇u, ∇u = Σ_b u_b ⊗ ∇N_b(ξ_a) from the element's shape gradients at its own
        nodes ξ_a (the B-matrix product without forming B)."""
        x = self.nodes(wall)
        sol = self.elasticity.solve(nodes=x)
        g, _, _ = self.element.gradients(x[self.layer.cells], points=self.element.ref_nodes)
        u = sol.u[0][self.layer.cells]  # (c, 15, 3)
        du = torch.einsum("cqbj,cbi->cqij", g, u)  # ∂u_i/∂x_j at node q
        strain = torch.stack(
            [du[..., 0, 0], du[..., 1, 1], du[..., 2, 2],
             du[..., 1, 2] + du[..., 2, 1], du[..., 0, 2] + du[..., 2, 0],
             du[..., 0, 1] + du[..., 1, 0]], dim=-1,
        )  # fmt: skip
        return strain @ self._C.to(strain).T

    def stress_ratio(self, wall: torch.Tensor) -> torch.Tensor:
        """J₂/κ² (n_cells, 15) at every node of every wedge, J₂ = σ_vm²/3."""
        return von_mises(self.node_stress(wall)) ** 2 / (3 * self.kappa2)

    def penalty(self, ratio: torch.Tensor) -> torch.Tensor:
        """f_J/κ⁴ = Σ_{J₂ > J_max} (J₂/κ² − (1 − ε))², a scalar."""
        return (torch.relu(ratio - self.ratio_max) ** 2).sum()

    def vertex_ratio(self, ratio: torch.Tensor) -> np.ndarray:
        """The largest J₂/κ² per outer triangle's wedge (f,), for pictures."""
        return ratio.detach().amax(1).numpy()


class StrengthProperties:
    """φ(α) = (m/m₀, f_J/κ⁴) of a :class:`StrengthModel` and the objective f(φ) = ω₁ φ₀² + ω₂ φ₁.

    Every evaluation that is a valid design (no fold, max J₂ ≤ J_max) and lighter than the best
    so far becomes :attr:`best` (wall, mass, max ratio, the evaluation counts and seconds when it
    was found): the penalty's minimum sits a little above J_max, so the run returns the lightest
    valid design it evaluated. ``first_valid`` records the first one (the paper's "until valid").
    """

    def __init__(self, model: StrengthModel, m0: float):
        self.model, self.m0 = model, float(m0)
        self.best: dict | None = None
        self.first_valid: dict | None = None
        self.counter = None  # () -> (n_full, n_sub, seconds), set by the run

    def __call__(self, alpha: torch.Tensor) -> torch.Tensor:
        model = self.model
        wall = model.shell.wall(alpha)
        if model.folded(wall):  # no solid: the line search steps back
            return torch.full((2,), math.inf, dtype=alpha.dtype)
        ratio = model.stress_ratio(wall)
        mass = model.mass(wall)
        # the evaluator differentiates in its own leaf: α itself in the full space, β (with
        # α = α₀ + Bβ not a leaf) in a subspace
        self._record(wall, float(mass.detach()), float(ratio.detach().max()), full=alpha.is_leaf)
        return torch.stack([mass / self.m0, model.penalty(ratio)])

    def _record(self, wall, mass: float, top: float, full: bool) -> None:
        if top > self.model.ratio_max:
            return
        n_full, n_sub, seconds = self.counter() if self.counter else (0, 0, 0.0)
        n_full, n_sub = (n_full + 1, n_sub) if full else (n_full, n_sub + 1)  # this one
        entry = {"wall": wall.detach().clone(), "mass": mass, "max_ratio": top,
                 "n_full": n_full, "n_sub": n_sub, "time_s": seconds}  # fmt: skip
        if self.first_valid is None:
            self.first_valid = entry
        if self.best is None or mass < self.best["mass"]:
            self.best = entry

    def objective(self, weights):
        w1, w2 = (float(w) for w in weights)
        return lambda q: w1 * q[0] ** 2 + w2 * q[1]

    def state_dict(self) -> dict:
        return {"best": self.best, "first_valid": self.first_valid}

    def load_state_dict(self, state: dict) -> None:
        self.best, self.first_valid = state["best"], state["first_valid"]
