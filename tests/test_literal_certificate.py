"""Certificates behind the paper-literal verdict (formation_lib.studies.literal_certificate).

Independent references: the LMI blocks rebuilt here with numpy from the problem's own builder
at random points, eigenvalues recomputed here, the analytic value of the structural
certificate (``C = 2 alpha v v^T``, ``D = 0``), and a perturbed problem that is feasible
(checked with an explicit solution), on which every certificate check must fail.
"""

import numpy as np
import pytest

from formation_lib.control.literal import LiteralSpec
from formation_lib.control.lmi import LmiProblem
from formation_lib.studies.literal_certificate import (
    DualCertificate,
    check_certificate,
    conditioned_margins,
    cross_term_problem,
    literal_certificate,
    lmi_maps,
    structural_certificate,
)

EPS = np.finfo(float).eps


@pytest.fixture(scope="module")
def spec():
    return LiteralSpec()


@pytest.fixture(scope="module")
def problem(spec):
    return cross_term_problem(spec)


@pytest.fixture(scope="module")
def maps(spec, problem):
    return lmi_maps(problem, spec.alpha)


@pytest.fixture(scope="module")
def solved(maps):
    # two kappas: the well-conditioned end and the one whose multipliers are the certificate
    return conditioned_margins(maps, kappas=(1.0, 1e6))


def _damped(problem: LmiProblem, c: float) -> LmiProblem:
    """The same blocks with ``A_i -> A_i - c I``: each block gains ``-2 c X``."""
    def build(X, M, alpha, bmat):
        return [(b, g - 2.0 * c * X) for b, g in problem.build(X, M, alpha, bmat)]
    return LmiProblem(problem.n, problem.m_shapes, build, objective=None)


def _blocks(problem, X, M, alpha=0.0):
    from formation_lib.control.lmi import bmat
    return np.stack([g for _, g in problem.build(X, M, alpha, bmat)])


def test_maps_reproduce_the_builder(maps, problem, rng):
    x = rng.normal(size=maps.n_var)
    X, M = maps.unpack(x)
    direct = _blocks(problem, X, M)
    via_maps = np.einsum("p,kpab->kab", x, maps.coefficients)
    # a sum of ~300 products of O(1) numbers: round-off ~300 eps times |x|_max
    np.testing.assert_allclose(via_maps, direct, atol=1e3 * EPS * np.abs(x).max())


def test_adjoint_is_the_transpose_of_the_maps(maps, rng):
    # <Z, G(x)> = <C, X> + D . m for random Z and x: the definition of the adjoint
    Z = rng.normal(size=maps.coefficients.shape[:1] + maps.coefficients.shape[2:])
    x = rng.normal(size=maps.n_var)
    X, _ = maps.unpack(x)
    C, D = maps.adjoint(Z)
    lhs = np.einsum("kab,kab->", np.einsum("p,kpab->kab", x, maps.coefficients),
                    (Z + np.swapaxes(Z, 1, 2)) / 2)
    assert abs(lhs - (np.sum(C * X) + D @ x[maps.n_x:])) < 1e-9  # ~1e5 terms of O(1)


def test_solver_certificate_rechecked_with_numpy(maps, solved):
    margins, cert = solved
    assert [m.status for m in margins] == ["optimal", "optimal"]
    Z = cert.Z
    # independent re-check, by hand here: eigenvalues of every Z_k, normalisation, the dual
    # equality's residual in the M directions and the sign of the X part
    assert np.linalg.eigvalsh((Z + np.swapaxes(Z, 1, 2)) / 2).min() > -1e-9  # solver tol 1e-8
    assert abs(np.trace(Z, axis1=1, axis2=2).sum() - 1.0) < 1e-6  # the dual of max t
    C, D = maps.adjoint(Z)
    assert np.linalg.norm(D) < 1e-8  # interior-point dual residual (tolerance 1e-8)
    c = np.linalg.eigvalsh(C)
    assert c[0] > -1e-9 and c[-1] > 1e-3  # C >= 0 with a clearly positive part
    check = check_certificate(maps, cert)
    np.testing.assert_allclose(check.c_eigenvalues, c, atol=1e-15)
    assert check.identity_residual <= check.tolerance  # maps == builder at random points
    # weak duality: the certified bound is above every achieved margin, and below zero
    for m in margins:
        bound = check.margin_bound(m.kappa, gain_norm=1e6)
        assert m.margin <= bound + 1e-6  # the solver's primal accuracy
        assert bound < -1e-2  # clearly away from zero, not round-off


def test_structural_certificate_has_its_analytic_value(spec, maps):
    cert = structural_certificate(spec, maps)
    np.testing.assert_array_equal(np.abs(cert.Z[:, :2, :]).max(), 0.0)  # v = (0, 0, 1)
    check = check_certificate(maps, cert)
    assert check.proves_infeasible
    assert check.min_eigenvalue >= 0.0  # h^2 v v^T: eigenvalues 0, 0, h^2 exactly
    assert abs(check.normalisation - 1.0) < 1e-14  # (sum h)^2 with 32 terms
    # alpha = 0: C = 2 alpha v v^T = 0 and D = 0, up to the summation round-off
    assert check.dual_residual <= check.tolerance
    assert np.abs(check.C).max() <= check.tolerance


def test_structural_certificate_with_a_decay_rate():
    spec = LiteralSpec(alpha=0.1)
    maps = lmi_maps(cross_term_problem(spec), spec.alpha)
    check = check_certificate(maps, structural_certificate(spec, maps))
    v = np.array([0.0, 0.0, 1.0])
    # sum_k <Z_k, G_k + 2 alpha X> = 2 alpha v^T X v: C = 2 alpha v v^T (derivation in module)
    np.testing.assert_allclose(check.C, 2 * 0.1 * np.outer(v, v), atol=check.tolerance)
    assert check.proves_infeasible
    # margin <= -2 alpha X_33 <= -2 alpha for X >= I
    assert check.margin_bound(1e6, 1e6) == pytest.approx(-0.2, abs=1e-9)


def test_checks_fail_on_a_feasible_perturbation(spec, problem, maps, solved):
    # A_i - I: X = I, M = 0 makes every block A_i + A_i^T - 2 I, whose largest eigenvalue is
    # -2 + |v_r sinc| <= -1.5 (the skew w_r entries cancel); so the problem is feasible and no
    # certificate of infeasibility may pass
    damped = _damped(problem, 1.0)
    X = np.eye(3)
    M = [np.zeros(s) for s in problem.m_shapes]
    assert np.linalg.eigvalsh(_blocks(damped, X, M)).max() == pytest.approx(-2.0 + spec.v_r)
    dmaps = lmi_maps(damped, spec.alpha)
    for cert in (solved[1], structural_certificate(spec, maps)):
        check = check_certificate(dmaps, cert)
        assert not check.proves_infeasible
        assert check.c_eigenvalues[0] < -1.0  # the -2 X term: C gains -2 I weighted by Z
        assert check.margin_bound(1.0, 0.0) > 0.0  # nothing ruled out at X = I, M = 0


def test_check_fails_on_a_perturbed_certificate(maps, solved):
    # an indefinite Z_k, or a Z that violates the dual equality, must be caught
    Z = solved[1].Z.copy()
    Z[0] -= 0.01 * np.eye(3)
    assert not check_certificate(maps, DualCertificate(Z, "shifted")).proves_infeasible
    Z = solved[1].Z.copy()
    Z[5] += 0.01 * np.diag([1.0, 0.0, 0.0])  # PSD, but breaks D = 0
    check = check_certificate(maps, DualCertificate(Z, "bumped"))
    assert check.min_eigenvalue >= -1e-9 and check.dual_residual > 1e-4
    assert not check.proves_infeasible


def test_bad_input_names_the_argument(maps, spec):
    with pytest.raises(ValueError, match="kappas"):
        conditioned_margins(maps, kappas=(0.5,))
    with pytest.raises(ValueError, match="certificate.Z"):
        check_certificate(maps, DualCertificate(np.zeros((3, 3, 3)), "wrong"))
    from formation_lib.control.conditions import _initial_block
    homog = LmiProblem(3, [], lambda X, M, a, bmat: [_initial_block(X, (0, -0.5, 0), bmat)])
    with pytest.raises(ValueError, match="not homogeneous"):
        lmi_maps(homog, 0.0)


def test_literal_certificate_summary(spec, problem):
    cert = literal_certificate(spec, problem=problem, kappas=(1.0, 100.0))
    assert cert.structural.proves_infeasible
    # at kappa = 100 the bound X <= kappa I is active: C is indefinite (its multiplier enters
    # C), so the solver's certificate speaks for cond(X) <= 100 only, through its bound
    assert cert.solver.c_eigenvalues[0] < 0
    assert cert.solver_bound < -1e-2
    assert cert.margins[-1].margin <= cert.solver_bound + 1e-6  # weak duality, solver accuracy
    text = cert.summary()
    assert "kappa 1)" in text and "proves the strict conditions infeasible" in text
