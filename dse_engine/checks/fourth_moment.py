"""Whether E‖e‖⁴ stays bounded under lost messages: what a Monte Carlo mean of ‖e_i‖² needs to be trusted.

A simulation's steady-state MSE is a mean of ‖e_i(t)‖² over runs and steps; its variance is finite only
when the fourth moment of the error stays bounded. Near the edge of mean-square stability it does not:
rare bursts of lost messages make ‖e‖² heavy-tailed, and a mean from 100 runs can land tens of per cent
off the exact value while its own standard error looks small.

With A_θ = S + Σ_k λ_k G_k, λ_k the loss indicators of one step (independent of e(t) and of each other;
:mod:`dse_engine.checks.second_moment`), Y = E[(e⊗e)(e⊗e)ᵀ] follows

    Y(t+1) = T₄(Y(t)) + (terms in E[e eᵀ] and the noise),   T₄(Y) = E[(A_θ⊗A_θ) Y (A_θ⊗A_θ)ᵀ],

so once the second moment is bounded, E‖e‖⁴ is bounded iff ρ(T₄) < 1 on the matrices Y that fourth
moments can be: e⊗e lies in the symmetric subspace Sym² of ℝ^{d²} (d = N·n_x), which A⊗A maps into
itself, so T₄ is restricted to Y = U Y_r Uᵀ with U an orthonormal basis of Sym² (:func:`symmetric_part`).

Exact test (N·n_x ≤ MAX_STATES): T₄ = E[A_θ^{⊗4}] expanded about S̄ = S + Σ_k p_k G_k, with
A_θ = S̄ + Σ_k δ_k G_k and δ_k = λ_k − p_k centred and independent. A product of δ's has zero mean
unless every δ_k in it occurs 0, 2, 3 or 4 times; E δ² = p(1 − p), E δ³ = p(1 − p)(1 − 2p),
E δ⁴ = p(1 − p)(1 − 3p + 3p²). T₄ maps positive semidefinite matrices to positive semidefinite ones, so
ρ(T₄) < 1 iff X − T₄(X) = I has a positive definite solution: one linear solve of size (d(d + 1)/2)².

Necessary condition (any size), the loss floor's argument with fourth powers: when every message into
node i is lost (probability q_i = Π p_k over its in-edges, independent of e(t)), e_i⁺ = (A + L_iC_i) e_i
plus noise. For a left eigenvector w of A + L_iC_i with eigenvalue μ, z = wᴴe_i then has
E|z⁺|⁴ ≥ q_i |μ|⁴ E|z|⁴ (Jensen over the zero-mean noise; every other outcome adds a non-negative
term), so ρ(T₄) ≥ q_i ρ(A + L_iC_i)⁴, and E‖e‖⁴ is unbounded when that reaches 1. On the paper's G_b
(λ = 10 unseen at node 1, one in-edge) this happens from p = 10⁻⁴: at 0.1 % loss the design is
mean-square stable (its loss margin is about 1 %) but its fourth moment is not bounded.

Bursty loss (Gilbert–Elliott chains): e⊗e is itself a Markov jump system, (e⊗e)⁺ = (A_θ⊗A_θ)(e⊗e) plus
terms in e and the noise, so E‖e‖⁴ is bounded iff the mode-conditioned second-moment map of the modes
A_θ⊗A_θ (on Sym², every lossy edge a mode axis; :class:`~dse_engine.checks.markov_loss.JumpSecondMoment`) has
ρ < 1, exact up to N·n_x = MAX_STATES and 2^E·(N·n_x)⁴ ≤ MAX_MODE_ENTRIES. The necessary condition holds with
q_i = Π_k (1 − b_k), the probability that node i's in-edges, all bad now, are all bad in the next step.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations, combinations_with_replacement

import numpy as np

from dse_engine.checks.markov_loss import MAX_MODE_ENTRIES, JumpSecondMoment, MarkovLoss
from dse_engine.checks.second_moment import SecondMoment, loss_operators
from dse_engine.checks.verification import spectral_radius
from dse_engine.model.gains import Gains, error_matrix
from dse_engine.model.loss_model import EdgeChains
from dse_engine.model.matrices import Matrix
from dse_engine.model.problem import Problem

MAX_STATES = 6  # N·n_x up to which T₄ is formed: (N·n_x)⁴ = 1296 unknowns
_IN, _OUT = "abcd", "efgh"  # einsum letters of the row and column index of each of the four factors
PAIRINGS = (((0, 1), (2, 3)), ((0, 2), (1, 3)), ((0, 3), (1, 2)))


@dataclass(frozen=True)
class FourthMoment:
    """Whether E‖e‖⁴ stays bounded; ``bounded`` None when undecided, with the reason in ``note``."""

    bounded: bool | None
    note: str | None = None


def necessary_bound(problem: Problem, gains: Gains, loss: Matrix) -> tuple[float, int | None]:
    """max_i q_i ρ(A + L_iC_i)⁴ (a lower bound on ρ(T₄)) and the node attaining it (None without edges)."""
    q = np.ones(problem.n_nodes)
    has_in_edge = np.zeros(problem.n_nodes, dtype=bool)
    for p, (_, target) in zip(loss, problem.edges, strict=True):
        q[target] *= p
        has_in_edge[target] = True
    best, node = 0.0, None
    for i in np.flatnonzero(has_in_edge):
        value = q[i] * spectral_radius(problem.A + gains.L[i] @ problem.C[i]) ** 4
        if node is None or value > best:
            best, node = float(value), int(i)
    return best, node


def fourth_moment_map(problem: Problem, gains: Gains, loss: Matrix) -> Matrix:
    """T₄ = E[A_θ^{⊗4}], (N·n_x)⁴ square (row-major Kronecker order), by the centred expansion above."""
    S, changes = loss_operators(problem, gains)
    loss = np.asarray(loss, dtype=float)
    mean = S + sum((p * G for p, G in zip(loss, changes, strict=True)), np.zeros_like(S))
    m2 = loss * (1 - loss)
    m3 = m2 * (1 - 2 * loss)
    m4 = m2 * (1 - 3 * loss + 3 * loss**2)
    pair = sum((w * np.einsum("ij,kl->ijkl", G, G) for w, G in zip(m2, changes, strict=True)), 0)
    triple = sum((w * np.einsum("ij,kl,mn->ijklmn", G, G, G) for w, G in zip(m3, changes, strict=True)), 0)
    # four equal δ_k: E δ⁴; the pairings' products count k = l once each, E δ² E δ², which is taken out
    quadruple = sum(
        (
            (w4 - 3 * w2**2) * np.einsum("ij,kl,mn,op->ijklmnop", G, G, G, G)
            for w2, w4, G in zip(m2, m4, changes, strict=True)
        ),
        0,
    )
    d = S.shape[0]
    slots = range(4)
    total = _place([(mean, (s,)) for s in slots])
    for a, b in combinations(slots, 2):
        total += _place([(pair, (a, b))] + [(mean, (s,)) for s in slots if s not in (a, b)])
    for a, b, c in combinations(slots, 3):
        total += _place([(triple, (a, b, c))] + [(mean, (s,)) for s in slots if s not in (a, b, c)])
    for first, second in PAIRINGS:
        total += _place([(pair, first), (pair, second)])
    total += _place([(quadruple, tuple(slots))])
    return total.reshape(d**4, d**4)


def _place(factors: list[tuple[np.ndarray, tuple[int, ...]]]) -> np.ndarray:
    """The outer product of ``factors``, each an array with a (row, column) index pair per slot it fills,
    as the 8-index tensor T[i₁i₂i₃i₄, j₁j₂j₃j₄]."""
    inputs = ["".join(_IN[s] + _OUT[s] for s in filled) for _, filled in factors]
    return np.einsum(",".join(inputs) + "->" + _IN + _OUT, *(array for array, _ in factors))


def fourth_moment(problem: Problem, gains: Gains, loss: Matrix | EdgeChains) -> FourthMoment:
    """Whether E‖e‖⁴ stays bounded with these loss probabilities, or these loss chains (assuming mean-square
    stability).

    Exact up to N·n_x = MAX_STATES; beyond, only the necessary condition is checked, and a pass
    leaves the answer undecided.
    """
    chains = loss if isinstance(loss, EdgeChains) else EdgeChains.independent(loss)
    bursty = chains.has_memory
    bound, node = necessary_bound(problem, gains, chains.stays_lost())
    if node is not None and bound >= 1:
        how = "keeps losing all its messages, once lost, with probability" if bursty else "loses all its messages"
        return FourthMoment(
            False,
            f"E‖e‖⁴ is unbounded: node '{problem.node_ids[node]}' {how}"
            f" q = {_product(problem, chains.stays_lost(), node):.3g}, and q·ρ(A + L_iC_i)⁴ = {bound:.3g} ≥ 1",
        )
    d = problem.stacked_states
    if d > MAX_STATES:
        return FourthMoment(None, f"N·n_x = {d} exceeds {MAX_STATES}, the size of the exact fourth-moment test")
    if bursty:
        return _markov_fourth_moment(problem, gains, chains)
    if _stable(symmetric_part(fourth_moment_map(problem, gains, chains.mean_loss), d), d * (d + 1) // 2):
        return FourthMoment(True)
    return FourthMoment(False, "E‖e‖⁴ is unbounded: the fourth-moment map has spectral radius ≥ 1")


def _markov_fourth_moment(problem: Problem, gains: Gains, chains: EdgeChains) -> FourthMoment:
    """The exact test under bursty loss: ρ of the jump system of the modes A_θ⊗A_θ on Sym² (module docstring)."""
    d, lossy = problem.stacked_states, int(chains.lossy.sum())
    if 2**lossy * d**4 > MAX_MODE_ENTRIES:
        return FourthMoment(
            None, f"2^{lossy} loss modes of (N·n_x)⁴ = {d**4} numbers exceed the exact fourth-moment test"
        )
    modes = MarkovLoss(SecondMoment(problem, error_matrix(problem, gains)), chains, every_edge=True)
    basis = _symmetric_basis(d)
    lifted = np.stack([basis.T @ np.kron(A, A) @ basis for A in modes.system.means])
    system = JumpSecondMoment(lifted, modes.system.transitions, chains.stationary()[modes.mode_edges])
    radius = system.radius().value
    if radius is None:
        return FourthMoment(None, "the spectral radius of the fourth-moment map did not converge")
    if radius < 1:
        return FourthMoment(True)
    return FourthMoment(False, f"E‖e‖⁴ is unbounded: the Markov fourth-moment map has spectral radius {radius:.3g} ≥ 1")


def _symmetric_basis(d: int) -> Matrix:
    """U: an orthonormal basis of Sym² ⊂ ℝ^{d²}, (d², d(d + 1)/2)."""
    U = np.zeros((d * d, d * (d + 1) // 2))
    for column, (i, j) in enumerate(combinations_with_replacement(range(d), 2)):
        U[i * d + j, column] = U[j * d + i, column] = 1.0 if i == j else np.sqrt(0.5)
    return U


def symmetric_part(T: Matrix, d: int) -> Matrix:
    """T₄ on the fourth moments only: (U⊗U)ᵀ T (U⊗U), U the orthonormal basis of Sym² ⊂ ℝ^{d²}."""
    m = d * (d + 1) // 2
    U = _symmetric_basis(d)
    tensor = T.reshape(d * d, d * d, d * d, d * d)
    return np.einsum("ra,sb,rstu,tc,ue->abce", U, U, tensor, U, U, optimize=True).reshape(m * m, m * m)


def _product(problem: Problem, loss: Matrix, node: int) -> float:
    return float(np.prod([p for p, (_, target) in zip(loss, problem.edges, strict=True) if target == node]))


def _stable(T: Matrix, size: int) -> bool:
    """ρ(T) < 1 for a positive map T on size × size matrices: X − T(X) = I has a solution X ≻ 0."""
    try:
        X = np.linalg.solve(np.eye(size * size) - T, np.eye(size).reshape(-1)).reshape(size, size)
    except np.linalg.LinAlgError:  # ρ(T) = 1 exactly
        return False
    return bool(np.all(np.isfinite(X)) and np.linalg.eigvalsh((X + X.T) / 2)[0] > 0)
