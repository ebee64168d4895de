"""The auto ladder by size: the factor-width certificate first on large networks; limits that name a mode."""

from __future__ import annotations

import numpy as np
import pytest

from dse_engine import DesignOptions, Problem, ProblemError, ProblemLimits, design, refusals, verify


def scalar_ring(n_nodes: int, options: DesignOptions | None = None, states: int = 1) -> Problem:
    """x(t+1) = 1.2 x(t), every node measures x, a directed ring: N·n_x = n_nodes·states."""
    edges = [(str(i + 1), str((i + 1) % n_nodes + 1)) for i in range(n_nodes)]
    return Problem.build(1.2 * np.eye(states), [np.eye(states)] * n_nodes, edges, options=options)


def test_auto_takes_the_factor_width_certificate_first_from_n_nx_100():
    result = design(scalar_ring(100))
    assert result.feasible and result.start == "factor_width"
    assert result.certificate.lyapunov == "factor_width" and [row.program for row in result.history] == ["factor_width"]
    assert verify(scalar_ring(100), result.gains).passed
    assert result.certificate.rate_bound >= result.performance.spectral_radius


def test_below_n_nx_100_auto_keeps_the_block_diagonal_sdp():
    result = design(scalar_ring(20))
    assert result.feasible and result.start == "block_diagonal" and result.certificate.lyapunov == "block_diagonal"


def test_the_consensus_weights_asked_for_keep_the_observer():
    plain = design(scalar_ring(6))
    weighted = design(scalar_ring(6, DesignOptions(weights="metropolis")))
    W = np.array(weighted.gains.W)
    assert weighted.feasible and np.allclose(W.sum(axis=1), 1) and not np.allclose(W, np.eye(6))
    assert weighted.verification.spectral_radius == pytest.approx(plain.verification.spectral_radius, rel=1e-9)


def test_each_size_limit_says_which_mode_takes_the_problem():
    big = scalar_ring(50, DesignOptions(lyapunov="block_diagonal"), states=10)
    (error,) = refusals(big)
    assert error.field == "options.lyapunov" and "'factor_width'" in error.message
    noisy = DesignOptions(objective="min_variance", noise={"process": 0.1, "measurement": 0.1})
    assert refusals(scalar_ring(50, noisy, states=10)) == []  # the factor-width path takes it
    with pytest.raises(ProblemError) as refused:
        Problem.build(np.eye(41), [np.eye(41)] * 100, limits=ProblemLimits())
    assert "N·n_x = 100·41 = 4100 exceeds the limit of 4000" in str(refused.value)
