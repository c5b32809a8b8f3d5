"""Stiffness of a solid cut into domains, each scaled along its own axes: closed-form in the
scaling factors, updated one domain at a time (Xie et al., paper 004 §5–6).

Why it is closed-form
---------------------
Scale a domain's reference coordinates x' (in its local frame Q: x = o + Q x') by
S = diag(s₁, s₂, s₃). The shape gradients become ∂N/∂x'ᵢ / sᵢ and the volume element gains
s₁s₂s₃, so every integral of the isotropic stiffness,

    c_ab(i, j) = ∫ ∂N_a/∂x'ᵢ ∂N_b/∂x'ⱼ dV,

is its unscaled value times mᵢⱼ = s₁s₂s₃ / (sᵢ sⱼ), for any element family and even curved cells.
The 3 × 3 block of K that couples nodes a and b is then

    K_ab[i, i] = Σ_k D_ab[i, k] m_kk,  D[i, k] = μ c(k, k) + δᵢₖ (λ + μ) c(i, i),
    K_ab[i, j] = O_ab[i, j] mᵢⱼ   (i ≠ j),  O[i, j] = λ c(i, j) + μ c(j, i),

in the local frame: three coefficients for a diagonal entry, one for an off-diagonal one (the
paper's "2–3 coefficients per entry"). Summed over a domain's cells they are precomputed once;
an edit evaluates them for the new s, rotates the blocks to the global frame (G K' Gᵀ with
G = R Q for a rotated domain) and writes them into the global matrix. The same coefficients with
∂m/∂s give ∂K/∂s exactly.

Local update (§6.1)
-------------------
Each domain keeps its node-pair blocks in its own segment of one value array. A global entry is
*exclusive* (one domain contributes) or *shared* (an interface node pair): editing a domain
rewrites its exclusive entries directly and re-sums the shared ones it touches. The sparsity
pattern, and so the symbolic factorization of the solver, never changes.

The matrix is held as the upper triangle (diagonal included) of K restricted to free dofs, in
the CSR layout :class:`~torchfem.linalg.pardiso.PardisoCholesky` takes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import torch

from .elements.isotropic import _lame
from .errors import TorchFEMError

__all__ = ["DomainStiffness", "scale_monomials"]

_EYE = np.eye(3)


def scale_monomials(s: torch.Tensor) -> torch.Tensor:
    """m_ij = s₁s₂s₃ / (s_i s_j) as a symmetric (…, 3, 3) matrix for scales s (…, 3)."""
    return s.prod(-1)[..., None, None] / (s[..., :, None] * s[..., None, :])


def scale_monomial_derivatives(s: torch.Tensor) -> torch.Tensor:
    """∂m_ij/∂s_c, (3, 3, 3) indexed [c, i, j], for one scale vector s (3,)."""
    m = scale_monomials(s)
    # m_ij ∝ s_c^(1 - [i == c] - [j == c]): the derivative is that exponent times m / s_c
    c = torch.arange(3)
    power = 1.0 - (c[:, None, None] == c[None, :, None]).to(s.dtype)
    power = power - (c[:, None, None] == c[None, None, :]).to(s.dtype)
    return power * m[None] / s[:, None, None]


@dataclass(frozen=True)
class _Domain:
    pairs: torch.Tensor  # (P, 2) global node pairs (p <= q) the domain's cells couple
    offset: int  # start of the domain's blocks in the value array (in blocks)
    exclusive_slots: torch.Tensor  # CSR slots this domain alone fills
    exclusive_src: torch.Tensor  # their positions in the flat value array
    shared_rows: torch.Tensor  # rows of the shared-entry sum the domain touches


class DomainStiffness:
    """Global stiffness of an isotropic solid whose cells belong to domains with local frames.

    Parameters
    ----------
    mesh : :class:`~torchfem.Mesh` of a 3D cell type (``tetra10``, ``tetra``, ``hexa`` …).
    material : :class:`~torchfem.materials.Isotropic` with one E and ν.
    cell_domain : (n_cells,) domain index of every cell, 0 … n_domains − 1.
    frames : (n_domains, 3, 3) orthonormal local axes per domain (columns), or None for the
        global axes; the scaling of domain d acts along ``frames[d]``'s columns.
    free : (n_dofs,) bool mask of the unknowns kept (the others are fixed to zero).

    Examples
    --------
    One unit cube of T4 cells, the whole of it one domain, stretched ×2 along x: its stiffness
    equals the one assembled directly from the stretched nodes.

    >>> import torch
    >>> from torchfem import Grid
    >>> from torchfem.materials import Isotropic
    >>> from torchfem.mesh_tools import hex_to_tetra
    >>> mesh = hex_to_tetra(Grid((1, 1, 1)))
    >>> free = torch.ones(mesh.n_dofs, dtype=torch.bool)
    >>> ds = DomainStiffness(mesh, Isotropic(1.0, 0.3), torch.zeros(6, dtype=torch.long), free=free)
    >>> scaled = ds.values(scales=torch.tensor([[2.0, 1.0, 1.0]])).clone()
    >>> direct = ds.direct_values(mesh.nodes * torch.tensor([2.0, 1.0, 1.0]))
    >>> bool(torch.allclose(scaled, direct, atol=1e-14))
    True
    """

    def __init__(self, mesh, material, cell_domain, *, frames=None, free=None):
        if mesh.dim != 3:
            raise TorchFEMError(f"DomainStiffness needs a 3D mesh, got dim {mesh.dim}")
        self.mesh = mesh
        self.lam, self.mu = _lame(material)
        dev, dt = mesh.device, mesh.dtype
        cell_domain = torch.as_tensor(cell_domain, dtype=torch.long, device=dev)
        if cell_domain.shape != (mesh.n_cells,):
            raise TorchFEMError(
                f"cell_domain must have shape ({mesh.n_cells},), got {tuple(cell_domain.shape)}"
            )
        if len(cell_domain) and int(cell_domain.min()) < 0:
            raise TorchFEMError("cell_domain must be >= 0")
        self.n_domains = int(cell_domain.max()) + 1 if len(cell_domain) else 0
        self.cell_domain = cell_domain
        frames = (
            torch.eye(3, dtype=dt, device=dev).expand(self.n_domains, 3, 3)
            if frames is None
            else torch.as_tensor(frames, dtype=dt, device=dev)
        )
        if frames.shape != (self.n_domains, 3, 3):
            raise TorchFEMError(
                f"frames must have shape ({self.n_domains}, 3, 3), got {tuple(frames.shape)}"
            )
        if not torch.allclose(frames.transpose(1, 2) @ frames, torch.eye(3, dtype=dt), atol=1e-9):
            raise TorchFEMError("frames must be orthonormal (columns are the local axes)")
        self.frames = frames.contiguous()
        free = (
            torch.ones(mesh.n_dofs, dtype=torch.bool, device=dev)
            if free is None
            else torch.as_tensor(free, dtype=torch.bool, device=dev)
        )
        self.free = free
        self._cells_of = [
            torch.nonzero(cell_domain == d).reshape(-1) for d in range(self.n_domains)
        ]
        self._build_pattern()
        self._coef = self.coefficients(mesh.nodes)

    # ------------------------------------------------------------------ structure
    def _local_pairs(self):
        """Local node pairs (a, b), a <= b, of one cell: (k(k+1)/2, 2)."""
        k = self.mesh.cells.shape[1]
        a, b = torch.triu_indices(k, k)
        return a, b

    def _ordered_pairs(self, cells: torch.Tensor):
        """Per cell, its node pairs ordered so that the first global node is the smaller:
        global (P_c, 2) pairs and the local indices (first, second), each (n, n_pairs)."""
        a, b = self._local_pairs()
        nodes = self.mesh.cells[cells]
        na, nb = nodes[:, a], nodes[:, b]
        swap = na > nb
        first = torch.where(swap, b, a)
        second = torch.where(swap, a, b)
        return torch.minimum(na, nb), torch.maximum(na, nb), first, second

    def _build_pattern(self) -> None:
        n_nodes = self.mesh.n_nodes
        index = torch.full((self.mesh.n_dofs,), -1, dtype=torch.long)
        free_dofs = torch.nonzero(self.free.cpu()).reshape(-1)
        index[free_dofs] = torch.arange(len(free_dofs))
        self.n = len(free_dofs)
        self._elem_pair = []  # per domain: (cells of d, n_pairs) -> domain pair index
        self._first_second = []
        pair_lists, offset = [], 0
        for d in range(self.n_domains):
            p, q, first, second = self._ordered_pairs(self._cells_of[d])
            keys, inverse = torch.unique((p * n_nodes + q).reshape(-1), return_inverse=True)
            self._elem_pair.append(inverse.reshape(p.shape))
            self._first_second.append((first, second))
            pair_lists.append(torch.stack([keys // n_nodes, keys % n_nodes], 1))
        # entries (row, col) of every block of every domain, in the flat value layout
        # (block g, i, j) -> g·9 + 3i + j
        all_pairs = torch.cat(pair_lists) if pair_lists else torch.zeros(0, 2, dtype=torch.long)
        i3 = torch.arange(3)
        rows = (3 * all_pairs[:, 0, None, None] + i3[None, :, None]).expand(-1, 3, 3).reshape(-1)
        cols = (3 * all_pairs[:, 1, None, None] + i3[None, None, :]).expand(-1, 3, 3).reshape(-1)
        src = torch.arange(len(rows))
        r, c = index[rows], index[cols]
        keep = (r >= 0) & (c >= 0) & (c >= r)
        r, c, src = r[keep], c[keep], src[keep]
        keys, slot = torch.unique(r * self.n + c, return_inverse=True)
        self.nnz = len(keys)
        row_of_slot = keys // self.n
        self.indices = (keys % self.n).numpy().astype(np.int64)
        self.indptr = np.zeros(self.n + 1, dtype=np.int64)
        self.indptr[1:] = np.cumsum(np.bincount(row_of_slot.numpy(), minlength=self.n))
        count = torch.bincount(slot, minlength=self.nnz)
        exclusive = count[slot] == 1
        # shared slots: a sparse sum over their contributors
        shared_slots = torch.nonzero(count > 1).reshape(-1)
        shared_row = torch.full((self.nnz,), -1, dtype=torch.long)
        shared_row[shared_slots] = torch.arange(len(shared_slots))
        sh = ~exclusive
        n_flat = 9 * len(all_pairs)
        self._shared_slots = shared_slots
        self._shared_sum = sp.csr_matrix(
            (np.ones(int(sh.sum())), (shared_row[slot[sh]].numpy(), src[sh].numpy())),
            shape=(len(shared_slots), n_flat),
        )
        self._domains = []
        offset = 0
        for pairs in pair_lists:
            lo, hi = 9 * offset, 9 * (offset + len(pairs))
            mine = (src >= lo) & (src < hi)
            ex = mine & exclusive
            order = torch.argsort(slot[ex])  # writes in CSR order
            touched = torch.unique(shared_row[slot[mine & sh]])
            self._domains.append(
                _Domain(pairs, offset, slot[ex][order], src[ex][order], touched[touched >= 0])
            )
            offset += len(pairs)
        self.n_blocks = offset
        self.blocks = torch.zeros(offset, 3, 3, dtype=self.mesh.dtype)
        self._values = torch.zeros(self.nnz, dtype=self.mesh.dtype)

    # ------------------------------------------------------------------ coefficients
    def _cell_integrals(self, d, coords, frame, straight=None) -> torch.Tensor:
        """c_ab(i, j) = ∫ ∂N_a/∂x_i ∂N_b/∂x_j dV (n_cells, n_pairs, 3, 3) of domain d's cells'
        ordered node pairs, along the axes of ``frame`` (3, 3); ``straight``: whether the cells
        are affine (checked if None)."""
        element = self.mesh.element
        first, second = self._first_second[d]
        if straight is None:
            straight = _straight(element, coords)
        if straight:
            # affine cell: ∂N/∂x' = ∂N/∂ξ G with G = J⁻¹ Q, so vec(c_ab) = |J| (Gᵀ ⊗ Gᵀ)
            # vec(R_ab) with the reference integrals R_ab = ∫ ∂N_a/∂ξ ⊗ ∂N_b/∂ξ dξ
            corners = coords[:, :4]
            J = (corners[:, 1:] - corners[:, :1]).transpose(1, 2)  # J[i, d] = ∂x_i/∂ξ_d
            detJ = torch.linalg.det(J)
            if bool((detJ <= 0).any()):
                raise TorchFEMError("a cell is inverted or degenerate (non-positive Jacobian)")
            G = torch.linalg.inv(J) @ frame  # (c, 3, 3)
            W = (G[:, :, None, :, None] * G[:, None, :, None, :]).reshape(-1, 9, 9)
            W = W * detJ[:, None, None]  # W[(p, q), (i, j)] = |J| G_pi G_qj
            k = coords.shape[1]
            R = self._reference_integrals(element, coords)  # (k·k, 9) ordered pairs
            return torch.bmm(R[first * k + second], W).view(len(coords), -1, 3, 3)
        else:
            g, dV, _ = element.gradients(coords)  # (c, q, k, 3), (c, q)
            if bool((dV <= 0).any()):
                raise TorchFEMError("a cell is inverted or degenerate (non-positive Jacobian)")
            g = g @ frame
            ga = torch.gather(g, 2, first[:, None, :, None].expand(-1, g.shape[1], -1, 3))
            gb = torch.gather(g, 2, second[:, None, :, None].expand(-1, g.shape[1], -1, 3))
            return torch.einsum("cqpi,cqpj,cq->cpij", ga, gb, dV)

    def _reference_integrals(self, element, like) -> torch.Tensor:
        if getattr(self, "_R", None) is None:
            pts, wts = element.rule(2)  # exact: ∂N/∂ξ of an affine quadratic cell is linear
            dN = torch.as_tensor(element.shape_grad(pts), dtype=like.dtype)  # (q, k, 3)
            w = torch.as_tensor(wts, dtype=like.dtype)
            self._R = torch.einsum("qap,qbr,q->abpr", dN, dN, w).reshape(-1, 9)
        return self._R

    def _summed_integrals(self, d: int, nodes, frame, straight=None) -> torch.Tensor:
        cells = self._cells_of[d]
        c = self._cell_integrals(d, nodes[self.mesh.cells[cells]], frame, straight)
        P = len(self._domains[d].pairs)
        return c.new_zeros(P, 3, 3).index_add_(
            0, self._elem_pair[d].reshape(-1), c.reshape(-1, 3, 3)
        )

    def coefficients(self, nodes: torch.Tensor) -> list[torch.Tensor]:
        """Per domain, the integrals c (P_d, 3, 3) of its node-pair blocks along its local
        axes, summed over its cells, for reference coordinates ``nodes`` (n_nodes, 3): the
        precomputed coefficients of the parametrization."""
        return [self._summed_integrals(d, nodes, self.frames[d]) for d in range(self.n_domains)]

    def block_map(self, m: torch.Tensor, G: torch.Tensor | None) -> torch.Tensor:
        """The 9 × 9 matrix taking a block's integrals vec(c) to its stiffness vec(K) for
        monomials ``m`` (3, 3) (or their derivatives) and rotation ``G`` (local axes -> global;
        None: identity): K' = λ (c∘m) + μ (c∘m)ᵀ + μ tr(c∘m) I, K = G K' Gᵀ (row-major vec)."""
        A = m.new_zeros(9, 9)
        i, j = torch.meshgrid(torch.arange(3), torch.arange(3), indexing="ij")
        i, j = i.reshape(-1), j.reshape(-1)
        A[3 * i + j, 3 * i + j] += self.lam * m[i, j]
        A[3 * i + j, 3 * j + i] += self.mu * m[i, j]
        k = torch.arange(3)
        A[(4 * k)[:, None], (4 * k)[None, :]] += self.mu * torch.diagonal(m)[None, :]
        return A if G is None else torch.kron(G, G) @ A

    def evaluate(self, c: torch.Tensor, m: torch.Tensor, G: torch.Tensor | None, out=None):
        """Blocks (P, 3, 3) in the global frame from integrals ``c`` (P, 3, 3), monomials ``m``
        (3, 3) and rotation ``G``: one (P, 9) × (9, 9) product, see :meth:`block_map`."""
        M = self.block_map(m, G)
        flat = torch.matmul(c.reshape(-1, 9), M.T, out=None if out is None else out.view(-1, 9))
        return flat.view(-1, 3, 3)

    # ------------------------------------------------------------------ assembly
    def _segment(self, d: int) -> torch.Tensor:
        dom = self._domains[d]
        return self.blocks[dom.offset : dom.offset + len(dom.pairs)]

    def _write(self, d: int, blocks: torch.Tensor | None = None) -> None:
        """Copy domain d's blocks (already in place if None) into its exclusive CSR slots."""
        dom = self._domains[d]
        if blocks is not None:
            self._segment(d).copy_(blocks)
        self._values[dom.exclusive_slots] = self.blocks.view(-1)[dom.exclusive_src]

    def _evaluate_into(self, d: int, scales, rotations) -> None:
        m = scale_monomials(scales[d])
        self.evaluate(self._coef[d], m, self._rotation(d, rotations), out=self._segment(d))
        self._write(d)

    def _resum_shared(self, rows: torch.Tensor | None = None) -> None:
        flat = self.blocks.view(-1).numpy()
        if rows is None:
            self._values[self._shared_slots] = torch.from_numpy(self._shared_sum @ flat)
        elif len(rows):
            r = rows.numpy()
            self._values[self._shared_slots[rows]] = torch.from_numpy(self._shared_sum[r] @ flat)

    def _rotation(self, d: int, rotations) -> torch.Tensor:
        G = self.frames[d]
        if rotations is not None:
            G = torch.as_tensor(rotations[d], dtype=G.dtype) @ G
        return G

    def values(self, scales=None, rotations=None, *, override=None) -> torch.Tensor:
        """CSR values (nnz,) of the upper triangle of K for every domain scaled by ``scales``
        (n_domains, 3) along its local axes and rotated by ``rotations`` (n_domains, 3, 3) or
        None; ``override`` maps a domain to blocks assembled otherwise (blended domains, see
        :meth:`domain_blocks`). The "DD assembly" of the paper. Returns the internal array
        (the next call overwrites it): copy it to keep it."""
        scales = self._scales(scales)
        for d in range(self.n_domains):
            if override is not None and d in override:
                self._write(d, override[d])
            else:
                self._evaluate_into(d, scales, rotations)
        self._resum_shared()
        return self._values

    def update(self, domains, scales=None, rotations=None, *, override=None) -> torch.Tensor:
        """Local update of the last assembled matrix (:meth:`values`, :meth:`direct_values`
        or :meth:`update`): rewrite only the entries of ``domains`` (their blocks for the given
        scales/rotations, or ``override[d]``) and re-sum the shared entries they touch; returns
        the current CSR values (a view of the internal array: copy it to keep it)."""
        scales = self._scales(scales)
        rows = []
        for d in domains:
            if override is not None and d in override:
                self._write(d, override[d])
            else:
                self._evaluate_into(d, scales, rotations)
            rows.append(self._domains[d].shared_rows)
        self._resum_shared(torch.unique(torch.cat(rows)) if rows else None)
        return self._values

    def domain_blocks(self, d: int, nodes: torch.Tensor, *, straight=None) -> torch.Tensor:
        """Blocks (P_d, 3, 3) of domain ``d`` in the global frame assembled directly from node
        coordinates ``nodes`` (n_nodes, 3) (a blended domain, or a check); ``straight=True``
        skips the check that quadratic cells are affine."""
        c = self._summed_integrals(d, nodes, torch.eye(3, dtype=nodes.dtype), straight)
        return self.evaluate(c, torch.ones(3, 3, dtype=nodes.dtype), None)

    def direct_values(self, nodes: torch.Tensor, *, straight=None) -> torch.Tensor:
        """CSR values (nnz,) assembled from node coordinates alone (the paper's "direct
        assembly"), with the same pattern; the internal array, as :meth:`values`."""
        for d in range(self.n_domains):
            self._write(d, self.domain_blocks(d, nodes, straight=straight))
        self._resum_shared()
        return self._values

    def derivative_blocks(self, d: int, scales, axis: int, rotations=None) -> torch.Tensor:
        """∂(blocks of domain d)/∂s_axis (P_d, 3, 3) at ``scales`` (global frame)."""
        s = self._scales(scales)[d]
        dm = scale_monomial_derivatives(s)[axis]
        return self.evaluate(self._coef[d], dm, self._rotation(d, rotations))

    def block_matvec(self, d: int, blocks: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """y = K_d u for domain d's blocks (P_d, 3, 3) (upper node pairs, expanded
        symmetrically) and nodal vectors u (n_nodes, 3, k) -> (n_nodes, 3, k)."""
        pairs = self._domains[d].pairs
        p, q = pairs[:, 0], pairs[:, 1]
        y = torch.zeros_like(u)
        y.index_add_(0, p, blocks @ u[q])
        off = p != q
        y.index_add_(0, q[off], blocks[off].transpose(1, 2) @ u[p[off]])
        return y

    def domain_nodes(self, d: int) -> torch.Tensor:
        """Nodes (sorted) of domain d's cells."""
        return torch.unique(self.mesh.cells[self._cells_of[d]])

    def cells_of(self, d: int) -> torch.Tensor:
        return self._cells_of[d]

    def _scales(self, scales) -> torch.Tensor:
        if scales is None:
            return torch.ones(self.n_domains, 3, dtype=self.mesh.dtype)
        s = torch.as_tensor(scales, dtype=self.mesh.dtype)
        if s.shape != (self.n_domains, 3):
            raise TorchFEMError(
                f"scales must have shape ({self.n_domains}, 3), got {tuple(s.shape)}"
            )
        if not bool((s > 0).all()) or not bool(torch.isfinite(s).all()):
            raise TorchFEMError("scales must be positive and finite")
        return s

    def scipy_upper(self, values: torch.Tensor):
        """The upper triangle as a scipy CSR matrix (n, n)."""
        return sp.csr_matrix((values.numpy(), self.indices, self.indptr), shape=(self.n, self.n))


def _straight(element, coords: torch.Tensor) -> bool:
    """True if a quadratic simplex's mid-edge nodes sit on their edges' midpoints (affine
    cells: the degree-2 rule integrates the stiffness exactly); always True for linear cells."""
    edges = getattr(element, "edges", None)
    if element.cell_type == "tetra10":
        from .elements.tetra import _EDGES

        edges = _EDGES
    if edges is None:
        return element.cell_type == "tetra"
    mids = torch.stack([(coords[:, a] + coords[:, b]) / 2 for a, b in edges], 1)
    size = (coords.amax(1) - coords.amin(1)).amax(-1, keepdim=True)[:, :, None]
    return bool(((coords[:, 4:] - mids).abs() <= 1e-10 * size).all())
