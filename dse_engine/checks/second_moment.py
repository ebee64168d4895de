"""The exact steady-state MSE with lost messages, from the second moment of the error.

With λ_k(t) ~ Bernoulli(p_k) the indicator that edge k's message is lost, the error
obeys e(t+1) = (S + Σ_k λ_k(t) G_k) e(t) + F ξ(t), where G_k adds K_k (e_i − e_j) to
block i (see :mod:`dse_engine.simulation.stochastic`). The λ_k are independent of e(t) and of
each other, so Σ(t) = E[e eᵀ] follows

    Σ(t+1) = S̄ Σ S̄ᵀ + Σ_k p_k (1 − p_k) G_k Σ G_kᵀ + F Ψ Fᵀ,    S̄ = S + Σ_k p_k G_k,

a linear map T of Σ. The errors are mean-square stable iff ρ(T) < 1; the stationary
Σ then solves (I − T) vec Σ = vec(F Ψ Fᵀ). T maps positive semidefinite matrices to
positive semidefinite ones, so ρ(T) < 1 iff X − T(X) = I has a positive definite
solution X (a Lyapunov theorem for positive maps): one linear solve, no eigenvalues.
T is (N·n)² × (N·n)², so it is formed densely for small networks only (the sizes are
:mod:`dse_engine.checks.evaluation`'s). Beyond, :class:`SecondMoment` applies T without forming it:
G_k = E_i K_k (E_i − E_j)ᵀ changes block row i only, so G_k X G_kᵀ is the single
block (i, i) = K_k (X_ii − X_ij − X_ji + X_jj) K_kᵀ and one application of T costs one
S̄ X S̄ᵀ plus n³ per edge. ρ(T) is then found by Arnoldi (ARPACK) on the symmetric X, and the
stationary Σ = Stein(V + spread(Σ)) by GMRES on the block-diagonal spread alone, with
the Stein solves of S̄ sharing one Schur decomposition.
T is positive, so ρ(T) is itself an eigenvalue with a positive semidefinite
eigenvector (Krein–Rutman); the power method on X ⪰ 0 is the fallback.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse
import scipy.sparse.linalg
from scipy.linalg import block_diag, schur
from scipy.linalg.lapack import dtrsyl

from dse_engine.model.gains import Gains, error_matrix
from dse_engine.model.matrices import Matrix
from dse_engine.model.noise import Noise
from dse_engine.model.problem import Problem

EIGEN_TOLERANCE = 1e-9  # relative accuracy of ρ(T) asked of ARPACK
EIGEN_BASIS = 15  # ARPACK's Krylov basis (ncv): at N·n_x = 400, 30 took 2–3 times as long for as many steps
EIGEN_RESTARTS = 100  # ARPACK's restarts per try: converged runs in the loss benchmark took ≤ 65
POWER_STEPS = 2_000  # the power method's budget when ARPACK fails
SPARSE_STATES = 100  # N·n_x from which S̄ X S̄ᵀ uses S̄'s block sparsity
# Up to this dimension of the symmetric map, forming T and its eigenvalues (about 45 ms at 325, N·n_x = 25) beats
# ARPACK once it needs more than DENSE_AFTER restarts (clustered leading eigenvalues, such as G_a's min_variance
# design, took it 100 ms per evaluation), so ARPACK gets that many and the formed map answers after.
DENSE_DIMENSION = 600
DENSE_AFTER = 30
SOLVE_TOLERANCE = 1e-10  # GMRES's relative residual for the stationary Σ
SOLVE_STEPS = 200  # and its budget of Stein solves


def loss_operators(problem: Problem, gains: Gains) -> tuple[Matrix, list[Matrix]]:
    """S and G_k, the change of S when edge k's message is lost."""
    n = problem.n_states
    S = error_matrix(problem, gains)
    changes = []
    for j, i in problem.edges:
        coupling = S[i * n : (i + 1) * n, j * n : (j + 1) * n]
        change = np.zeros_like(S)
        change[i * n : (i + 1) * n, i * n : (i + 1) * n] = coupling
        change[i * n : (i + 1) * n, j * n : (j + 1) * n] = -coupling
        changes.append(change)
    return S, changes


def second_moment_map(problem: Problem, gains: Gains, loss: Matrix) -> Matrix:
    """T with vec(T(Σ)) = T vec(Σ), row-major vec."""
    return SecondMoment(problem, error_matrix(problem, gains)).formed(np.asarray(loss, dtype=float))


@dataclass(frozen=True, eq=False)
class Radius:
    """ρ(T) and its eigenvector (vec X, X ⪰ 0) to warm-start the next one; value None: no convergence."""

    value: float | None
    vector: Matrix | None = None


class SecondMoment:
    """The second-moment map T of the error matrix ``S`` of one set of gains, applied without forming it
    (one per gains: :attr:`dse_engine.checks.evaluation.Evaluation.moment`).

    ``loss`` is always one probability per edge of ``problem.edges``. The loss of
    edge k = (j → i) changes block row i of S only (G_k = E_i K_k (E_i − E_j)ᵀ with
    K_k = S_ij), so G_k X G_kᵀ is zero outside block (i, i).
    """

    def __init__(self, problem: Problem, S: Matrix):
        n = problem.n_states
        self.n, self.N = n, problem.n_nodes
        self.S = S
        self.sources = np.array([j for j, _ in problem.edges], dtype=int)
        self.targets = np.array([i for _, i in problem.edges], dtype=int)
        blocks = self.S.reshape(self.N, n, self.N, n)
        self.couplings = blocks[self.targets, :, self.sources, :]  # (E, n, n): K_k

    @property
    def size(self) -> int:
        return self.n * self.N

    def operator_mean(self, loss: Matrix) -> Matrix | scipy.sparse.csr_array:
        """S̄, sparse on large networks (S̄ has the graph's block sparsity), for repeated :meth:`apply`."""
        mean = self.mean(loss)
        return scipy.sparse.csr_array(mean) if self.size > SPARSE_STATES else mean

    def mean(self, loss: Matrix) -> Matrix:
        """S̄ = S + Σ_k p_k G_k."""
        n, N = self.n, self.N
        mean = self.S.copy()
        blocks = mean.reshape(N, n, N, n)
        for k, (j, i) in enumerate(zip(self.sources, self.targets, strict=True)):
            change = loss[k] * self.couplings[k]
            blocks[i, :, i, :] += change
            blocks[i, :, j, :] -= change
        return mean

    def formed(self, loss: Matrix) -> Matrix:
        """T itself, (N·n)² × (N·n)²: S̄ ⊗ S̄ + Σ_k p_k (1 − p_k) G_k ⊗ G_k, for small networks only."""
        n = self.n
        mean = self.mean(loss)
        T = np.kron(mean, mean)
        for k, (j, i) in enumerate(zip(self.sources, self.targets, strict=True)):
            if loss[k] > 0:
                G = np.zeros_like(mean)
                G[i * n : (i + 1) * n, i * n : (i + 1) * n] = self.couplings[k]
                G[i * n : (i + 1) * n, j * n : (j + 1) * n] = -self.couplings[k]
                T += loss[k] * (1 - loss[k]) * np.kron(G, G)
        return T

    def apply(self, X: Matrix, loss: Matrix, mean: Matrix | None = None) -> Matrix:
        """T(X) = S̄ X S̄ᵀ + Σ_k p_k (1 − p_k) G_k X G_kᵀ; ``mean`` is S̄ if already built."""
        mean = self.mean(loss) if mean is None else mean
        if scipy.sparse.issparse(mean):
            return (mean @ (mean @ X).T).T + self.spread(X, loss)
        return mean @ X @ mean.T + self.spread(X, loss)

    def adjoint(self, Y: Matrix, loss: Matrix) -> Matrix:
        """T*(Y) = S̄ᵀ Y S̄ + Σ_k p_k (1 − p_k) G_kᵀ Y G_k, the map whose Lyapunov inequalities the lossy design LMI
        imposes (λ²Q ⪰ T*(Q)); G_kᵀ Y G_k = (E_i − E_j) K_kᵀ Y_ii K_k (E_i − E_j)ᵀ needs block (i, i) of Y only."""
        n, N = self.n, self.N
        mean = self.mean(loss)
        result = mean.T @ Y @ mean
        blocks = result.reshape(N, n, N, n)
        Y4 = Y.reshape(N, n, N, n)
        for k, (j, i) in enumerate(zip(self.sources, self.targets, strict=True)):
            weight = loss[k] * (1 - loss[k])
            if weight == 0:
                continue
            term = weight * (self.couplings[k].T @ Y4[i, :, i, :] @ self.couplings[k])
            blocks[i, :, i, :] += term
            blocks[j, :, j, :] += term
            blocks[i, :, j, :] -= term
            blocks[j, :, i, :] -= term
        return (result + result.T) / 2

    def spread(self, X: Matrix, loss: Matrix) -> Matrix:
        """Σ_k p_k (1 − p_k) G_k X G_kᵀ: block diagonal."""
        return self.block_diagonal(self.spread_blocks(X, loss))

    def spread_blocks(self, X: Matrix, loss: Matrix) -> Matrix:
        """The diagonal blocks (N, n, n) of :meth:`spread`, the only nonzero ones."""
        n, N = self.n, self.N
        diagonal = np.zeros((N, n, n), dtype=X.dtype)
        if not len(self.targets):
            return diagonal
        s, t = self.sources, self.targets
        X4 = X.reshape(N, n, N, n)
        difference = X4[t, :, t, :] - X4[t, :, s, :] - X4[s, :, t, :] + X4[s, :, s, :]
        weight = (loss * (1 - loss))[:, None, None]
        terms = weight * (self.couplings @ difference @ self.couplings.transpose(0, 2, 1))
        np.add.at(diagonal, t, terms)
        return diagonal

    def block_diagonal(self, blocks: Matrix) -> Matrix:
        """The N·n × N·n matrix with diagonal blocks ``blocks`` (N, n, n), zero elsewhere."""
        n, N = self.n, self.N
        result = np.zeros((N * n, N * n), dtype=blocks.dtype)
        nodes = np.arange(N)
        result.reshape(N, n, N, n)[nodes, :, nodes, :] = blocks
        return result

    def spectral_radius(self, loss: Matrix, start: Matrix | None = None) -> Radius:
        """ρ(T) by ARPACK from ``start`` (a previous Radius.vector), the power method if ARPACK fails.

        T is restricted to the symmetric matrices (orthonormal half-vectorization): its Perron eigenvector X ⪰ 0
        is symmetric, so ρ(T) is unchanged, while the skew-symmetric half of the spectrum (at p = 0 a second copy
        of the products λ_iλ_j, i < j, of S's eigenvalues) and half of ARPACK's work go.
        """
        d = self.size
        mean = self.operator_mean(loss)
        symmetric = Symmetric(d)
        start = np.eye(d).ravel() if start is None else start
        if symmetric.dimension <= 36:  # ARPACK needs k < dimension − 1 and a few more; tiny maps are formed
            return self._formed(symmetric, loss, mean)
        formed = symmetric.dimension <= DENSE_DIMENSION
        operator = scipy.sparse.linalg.LinearOperator(
            (symmetric.dimension, symmetric.dimension),
            matvec=lambda v: symmetric.pack(self.apply(symmetric.unpack(v), loss, mean)),
            dtype=float,
        )
        # k = 2: the leading eigenvalue is often in a cluster (ρ(S)² sits there with multiplicity), where k = 1
        # stops on a neighbour; measured on G_b, k = 2 matches the dense eigenvalues to 10⁻⁸. ARPACK sometimes
        # stalls on such clusters (the benchmarks' ring_problem(30, 10) at p = 0.222, with 15 vectors or 20, warm
        # or cold) and converges with 30, so a second try starts afresh with twice the basis.
        attempts = [(symmetric.pack(start.reshape(d, d)), EIGEN_BASIS), (symmetric.pack(np.eye(d)), 2 * EIGEN_BASIS)]
        for first, basis in attempts[:1] if formed else attempts:
            try:
                values, vectors = scipy.sparse.linalg.eigs(
                    operator,
                    k=2,
                    which="LM",
                    v0=first,
                    tol=EIGEN_TOLERANCE,
                    ncv=min(symmetric.dimension - 1, basis),
                    maxiter=DENSE_AFTER if formed else EIGEN_RESTARTS,
                )
                break
            except scipy.sparse.linalg.ArpackError:  # ArpackNoConvergence among them
                continue
        else:
            return self._formed(symmetric, loss, mean) if formed else self._power(loss, mean, start)
        top = int(np.argmax(np.abs(values)))
        vector = vectors[:, top]
        vector = vector.real if np.linalg.norm(vector.real) >= np.linalg.norm(vector.imag) else vector.imag
        return Radius(float(np.abs(values[top])), symmetric.unpack(vector).ravel())

    def _formed(self, symmetric: Symmetric, loss: Matrix, mean: Matrix) -> Radius:
        """ρ(T) from the eigenvalues of T formed on the symmetric matrices, one application per basis matrix."""
        T = np.column_stack(
            [symmetric.pack(self.apply(symmetric.unpack(e), loss, mean)) for e in np.eye(symmetric.dimension)]
        )
        return Radius(float(np.max(np.abs(np.linalg.eigvals(T)))))

    def _power(self, loss: Matrix, mean: Matrix, start: Matrix) -> Radius:
        """Collatz–Wielandt bounds β X ⪯ T(X) ⪯ α X along the power iterates X ≻ 0: β ≤ ρ(T) ≤ α."""
        d = self.size
        X = start.reshape(d, d)
        X = (X + X.T) / 2
        X = X + max(0.0, -np.linalg.eigvalsh(X)[0]) * np.eye(d) + 1e-12 * np.trace(np.abs(X)) * np.eye(d)
        for _ in range(POWER_STEPS):
            Y = self.apply(X, loss, mean)
            Y = (Y + Y.T) / 2
            try:
                root = np.linalg.cholesky(X)
            except np.linalg.LinAlgError:
                break
            inverse = np.linalg.inv(root)
            ratios = np.linalg.eigvalsh(inverse @ Y @ inverse.T)
            low, high = ratios[0], ratios[-1]
            if high - low <= EIGEN_TOLERANCE * high:
                return Radius(float((low + high) / 2), X.ravel())
            X = (X + Y / high) / 2  # the averaged step damps equal-modulus complex pairs
            X /= np.linalg.norm(X)
        return Radius(None)

    def stationary(self, loss: Matrix, V: Matrix) -> Matrix | None:
        """Σ = T(Σ) + V (requires ρ(T) < 1); None if the solve fails.

        Σ = Stein(V + D) with D = spread(Σ) block diagonal, so GMRES runs on the N·n² entries of D,
        D − spread(Stein(D)) = spread(Stein(V)), not on the (N·n)² of Σ, with S̄'s Schur form computed once
        (:class:`_Stein`).
        """
        N, n = self.N, self.n
        mean = self.mean(loss)
        if not np.max(np.abs(np.linalg.eigvals(mean))) < 1:
            return None
        stein = _Stein(mean)
        first = self.spread_blocks(stein(V), loss).ravel()
        operator = scipy.sparse.linalg.LinearOperator(
            (first.size, first.size),
            matvec=lambda v: v - self.spread_blocks(stein(self.block_diagonal(v.reshape(N, n, n))), loss).ravel(),
            dtype=float,
        )
        # unrestarted, as its vectors are short; restarted GMRES on vec Σ ran out of steps on the benchmarks' rings
        spread, info = scipy.sparse.linalg.gmres(
            operator, first, x0=first, rtol=SOLVE_TOLERANCE, restart=SOLVE_STEPS, maxiter=1
        )
        if info != 0 or not np.all(np.isfinite(spread)):
            return None
        return stein(V + self.block_diagonal(spread.reshape(N, n, n)))


class _Stein:
    """Z = A Z Aᵀ + Y for many Y with one Schur decomposition (ρ(A) < 1).

    By the Cayley transform B = (A − I)(A + I)⁻¹ (Re λ(B) < 0) the Stein equation becomes the Lyapunov
    equation B Z + Z Bᵀ = −2 C Y Cᵀ, C = (A + I)⁻¹ (as scipy's solve_discrete_lyapunov does for large A, which
    repeats the Schur decomposition at every call); with B = U R Uᵀ, each solve is one triangular Sylvester
    solve (LAPACK trsyl) and four products.
    """

    def __init__(self, A: Matrix):
        identity = np.eye(len(A))
        C = np.linalg.inv(A + identity)
        self.R, self.U = schur((A - identity) @ C, output="real")
        self.W = self.U.T @ C

    def __call__(self, Y: Matrix) -> Matrix:
        Y = (Y + Y.T) / 2
        Z, scale, info = dtrsyl(self.R, self.R, -2 * (self.W @ Y @ self.W.T), tranb="T")
        if info < 0:
            raise np.linalg.LinAlgError(f"trsyl: argument {-info} is invalid")
        Z = self.U @ (Z / scale) @ self.U.T
        return (Z + Z.T) / 2


class Symmetric:
    """The symmetric d × d matrices as vectors of length d(d + 1)/2, isometrically (off-diagonal entries ×√2)."""

    def __init__(self, d: int):
        self.d = d
        self.upper = np.triu_indices(d, 1)
        self.dimension = d * (d + 1) // 2

    def pack(self, X: Matrix) -> Matrix:
        X = (X + X.T) / 2
        return np.concatenate([np.diag(X), np.sqrt(2) * X[self.upper]])

    def unpack(self, v: Matrix) -> Matrix:
        X = np.zeros((self.d, self.d), dtype=v.dtype)
        X[self.upper] = v[self.d :] / np.sqrt(2)
        X = X + X.T
        X[np.diag_indices(self.d)] = v[: self.d]
        return X


def noise_input(problem: Problem, gains: Gains, noise: Noise) -> Matrix:
    """F Ψ Fᵀ with F ξ = (1⊗I) w + blkdiag(L_i) v: the covariance of the noise driving e."""
    n, N = problem.n_states, problem.n_nodes
    F = np.hstack([np.tile(np.eye(n), (N, 1)), block_diag(*gains.L)])
    return F @ block_diag(noise.process, noise.stacked_measurement()) @ F.T
