"""LMI machinery (formation_lib.control.lmi) on problems with known answers."""

import numpy as np
import pytest

from formation_lib.control.lmi import Block, CertificateError, LmiInfeasibleError, LmiProblem, bmat

# a Hurwitz matrix whose slowest eigenvalue is -0.7 (with a complex pair at -1.5 +- 2j)
A_STABLE = np.array([[-0.7, 0.0, 0.0], [0.0, -1.5, 2.0], [0.0, -2.0, -1.5]])


def _lyapunov(A):
    def build(X, M, alpha, bmat):
        return [(Block("stability (18), rule", (0,)), A @ X + X @ A.T + 2 * alpha * X)]
    return build


def test_max_decay_rate_of_a_linear_system_is_its_slowest_eigenvalue():
    # for one linear system, X A^T + A X + 2 alpha X < 0 is feasible iff alpha < -max Re eig(A)
    problem = LmiProblem(3, [], _lyapunov(A_STABLE), margin=1e-7)
    alpha = problem.max_alpha(hi=5.0, tol=1e-4)
    # bisection tolerance 1e-4; the 1e-7 margin shifts the supremum by ~margin / lambda(X) << 1e-4
    assert alpha == pytest.approx(0.7, abs=2e-4)


def test_unstable_system_is_reported_infeasible():
    A = np.diag([0.1, -1.0, -1.0])
    with pytest.raises(LmiInfeasibleError, match="not solved to optimality") as info:
        LmiProblem(3, [], _lyapunov(A)).solve(0.0)
    assert info.value.status in ("infeasible", "infeasible_inaccurate")


def test_state_feedback_design_meets_the_decay_rate():
    # double integrator plus an unstable mode; u = -F x with F = M X^-1
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.5]])
    B = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])

    def build(X, M, alpha, bmat):
        G = A @ X + X @ A.T - B @ M[0] - M[0].mT @ B.T + 2 * alpha * X
        return [(Block("stability (18), rule", (0,)), G)]

    sol = LmiProblem(3, [(2, 3)], build, objective=None).solve(0.4)
    eig = np.linalg.eigvals(A - B @ sol.F[0])
    # V' <= -2 alpha V implies every closed-loop eigenvalue has Re <= -alpha
    assert eig.real.max() <= -0.4 + 1e-9
    assert sol.status == "optimal" and sol.solver == "CLARABEL"
    assert sol.solver_version != "unknown"
    np.testing.assert_allclose(sol.P @ sol.X, np.eye(3), atol=1e-9)  # P = X^-1 by definition


def test_recheck_uses_numpy_and_names_the_block():
    problem = LmiProblem(3, [], _lyapunov(A_STABLE))
    sol = problem.solve(0.2)
    assert sol.min_margin > 0
    by_hand = -np.linalg.eigvalsh(A_STABLE @ sol.X + sol.X @ A_STABLE.T + 0.4 * sol.X)[-1]
    fam = sol.min_margin_by_family()["stability (18), rule"]
    assert fam == pytest.approx(by_hand, rel=1e-12)  # same arithmetic, independent code path
    # a wrong X (negative definite) gives negative margins
    bad = problem.recheck(-np.eye(3), [], 0.2)
    assert min(bm.margin for bm in bad) < 0


def test_wrong_sign_after_the_solve_raises_certificate_error(monkeypatch):
    problem = LmiProblem(3, [], _lyapunov(A_STABLE))
    original = problem.recheck

    def tampered(X, F, alpha):
        # as if the solver had claimed a rate its X does not deliver (0.7 is the system's limit)
        return original(X, F, alpha + 1.0)

    monkeypatch.setattr(problem, "recheck", tampered)
    with pytest.raises(CertificateError, match=r"stability \(18\), rule rule 0|rule 0") as info:
        problem.solve(0.2)
    assert info.value.family == "stability (18), rule"
    assert info.value.rules == (0,)


def test_infeasible_bound_is_named():
    # stable system, but the initial-condition LMI asks for e0 inside X while the output bound
    # forces X <= 0.1 I (Schur complement of [[0.01 I, X], [X, I]]); dropping either restores
    # feasibility, and the message must name them
    e0 = np.array([[1.0], [0.0], [0.0]])

    def build(X, M, alpha, bm):
        out = _lyapunov(A_STABLE)(X, M, alpha, bm)
        out.append((Block("initial condition (19)", sense=">0", optional=True),
                    bm([[np.ones((1, 1)), e0.T], [e0, X]])))
        out.append((Block("output bound (21)", sense=">0", optional=True),
                    bm([[0.01 * np.eye(3), X], [X, np.eye(3)]])))
        return out

    with pytest.raises(LmiInfeasibleError, match="initial condition \\(19\\)"):
        LmiProblem(3, [], build).solve(0.0)


def test_scs_gives_the_same_certificate_within_its_accuracy():
    a = LmiProblem(3, [], _lyapunov(A_STABLE), objective=lambda X, M: -sum(X[i, i]
                                                                           for i in range(3)),
                   margin=1e-3).solve(0.2)
    b = LmiProblem(3, [], _lyapunov(A_STABLE), objective=lambda X, M: -sum(X[i, i]
                                                                           for i in range(3)),
                   margin=1e-3, solver="SCS").solve(0.2)
    assert b.solver == "SCS"
    np.testing.assert_allclose(a.X, b.X, atol=1e-5)  # SCS run at eps 1e-9; first-order slack


def test_bmat_broadcasts_batches():
    X = np.arange(2 * 9.0).reshape(2, 3, 3)
    out = bmat([[np.ones((1, 1)), np.zeros((1, 3))], [np.zeros((3, 1)), X]])
    assert out.shape == (2, 4, 4)
    np.testing.assert_array_equal(out[1, 1:, 1:], X[1])


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="margin"):
        LmiProblem(3, [], _lyapunov(A_STABLE), margin=0.0)
    with pytest.raises(ValueError, match="solver must be one of"):
        LmiProblem(3, [], _lyapunov(A_STABLE), solver="MOSEK")
    with pytest.raises(ValueError, match="sense"):
        Block("x", sense="<=0")


def test_a_first_solver_that_stops_short_falls_back_to_the_second(monkeypatch):
    # what adaptive._pdc_largest meets at a bisection boundary (CLARABEL optimal_inaccurate,
    # then SCS): here CLARABEL is stopped after 2 iterations, so its status is not optimal
    from formation_lib.control import lmi

    def problem():
        return LmiProblem(3, [], _lyapunov(A_STABLE), objective=lambda X, M: -sum(
            X[i, i] for i in range(3)), margin=1e-3)

    full = problem().solve(0.2)
    monkeypatch.setitem(lmi._SOLVER_OPTIONS, "CLARABEL", {"max_iter": 2})
    short = problem()
    assert not short.is_feasible(0.2)  # the bisection does not fall back: "not at this rate"
    sol = short.solve(0.2)
    assert (full.solver, sol.solver) == ("CLARABEL", "SCS")
    np.testing.assert_allclose(sol.X, full.X, atol=1e-5)  # SCS at eps 1e-9, as above


def _solvers_called(monkeypatch) -> list[str]:
    import cvxpy

    called = []
    solve = cvxpy.Problem.solve

    def recording(self, *args, **kwargs):
        called.append(kwargs.get("solver"))
        return solve(self, *args, **kwargs)

    monkeypatch.setattr(cvxpy.Problem, "solve", recording)
    return called


def test_no_fallback_after_an_inaccurate_answer(monkeypatch):
    # lmi.FALLBACK_STATUSES: CLARABEL's optimal_inaccurate (what a decay-rate bisection's
    # boundary gives, adaptive._pdc_largest) is an answer: raised at once, SCS not tried (it
    # spent 24-94 s there and never came back optimal). Made here by stopping CLARABEL after 2
    # iterations with its "reduced accuracy" tolerances loose, which it then reports as
    # AlmostSolved (optimal_inaccurate), not MaxIterations (user_limit, above)
    from formation_lib.control import lmi

    monkeypatch.setitem(lmi._SOLVER_OPTIONS, "CLARABEL", {
        "max_iter": 2, **{f"reduced_tol_{k}": 1e3 for k in ("gap_abs", "gap_rel", "feas",
                                                            "ktratio")}})
    problem = LmiProblem(3, [], _lyapunov(A_STABLE), objective=lambda X, M: -sum(
        X[i, i] for i in range(3)), margin=1e-3)
    called = _solvers_called(monkeypatch)
    with pytest.raises(LmiInfeasibleError, match="'optimal_inaccurate' from CLARABEL") as info:
        problem.solve(0.2)
    assert info.value.status == "optimal_inaccurate"
    assert called == ["CLARABEL"]


def test_no_fallback_after_infeasible(monkeypatch):
    # CLARABEL's infeasibility certificate is an answer too: SCS said infeasible after it every
    # time (5-6 s each on the literal reading's 528-block problem)
    called = _solvers_called(monkeypatch)
    with pytest.raises(LmiInfeasibleError) as info:
        LmiProblem(3, [], _lyapunov(np.diag([0.1, -1.0, -1.0]))).solve(0.0)
    assert info.value.status == "infeasible"
    assert called == ["CLARABEL"]
