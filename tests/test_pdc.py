"""The three readings of the paper's fuzzy kinematic controller (formation_lib.control.pdc).

Independent references: sympy substitutions of eqs. (11)-(12), the error dynamics of
formation_lib.robot.posture, eigenvalues recomputed here from the returned matrices, simulated
trajectories of the kinematic and full loops, and the structural argument of reading 1.
"""

import itertools

import numpy as np
import pytest
import sympy as sp

from formation_lib.control.conditions import Region
from formation_lib.control.factory import CONTROLLER_NAMES, make_controller
from formation_lib.control.kanayama import Kanayama, KanayamaGains
from formation_lib.control.kanayama_lmi import (
    KanayamaLmiSpec,
    design_kanayama_lmi,
    kanayama_error_model,
    kanayama_premises,
)
from formation_lib.control.literal import (
    LiteralPdcController,
    LiteralSpec,
    closed_loop_jacobian,
    literal_error_model,
    literal_premises,
    literal_rules,
)
from formation_lib.control.lmi import LmiInfeasibleError
from formation_lib.control.pdc import (
    PdcController,
    PdcSpec,
    design_pdc,
    pdc_error_model,
    pdc_premises,
    pdc_rules,
)
from formation_lib.reference.curves import circle
from formation_lib.robot.posture import error_dynamics
from formation_lib.sim.simulate import simulate
from formation_lib.studies.literal_verdict import literal_verdict

# the speeds the default region covers, on circles turning at the default w_r = -0.25 rad/s
SPEEDS = (0.2, 0.5, 0.8)


def _random_errors(rng, region: Region, n: int) -> np.ndarray:
    return rng.uniform(-region.half_widths, region.half_widths, size=(n, 3))


# --- derivations (sympy) -------------------------------------------------------------------------

ex, ey, eth, vr, wr, vb, wb, kx, ky, kt = sp.symbols(
    "e_x e_y e_theta v_r w_r v_b w_b k_x k_y k_theta", real=True)


def _eq11(v, w):
    """Eq. (11), as printed (its matrices are consistent with eq. 10 corrected)."""
    drift = sp.Matrix([[sp.cos(eth), 0], [sp.sin(eth), 0], [0, 1]]) * sp.Matrix([vr, wr])
    return drift + sp.Matrix([[-1, ey], [0, -ex], [0, -1]]) * sp.Matrix([v, w])


def test_eq11_matches_the_library_error_dynamics(rng):
    f = sp.lambdify((ex, ey, eth, vr, wr, vb, wb), _eq11(vb, wb), "numpy")
    for e, v, w, v_r, w_r in zip(_random_errors(rng, Region(), 20), rng.normal(size=20),
                                  rng.normal(size=20), rng.uniform(0.2, 1, 20),
                                  rng.normal(size=20), strict=True):
        np.testing.assert_allclose(f(*e, v_r, w_r, v, w).ravel(),
                                   error_dynamics(e, v=v, w=w, v_r=v_r, w_r=w_r), atol=1e-14)


def _same_as_library(A, B, model, rng) -> None:
    """The sympy matrices equal the library's ``model(e, v_r, w_r)`` on random points."""
    region = Region()
    e = _random_errors(rng, region, 50)
    e[0, 2] = 0.0  # sinc's removable point: the library's value there is the limit 1
    v_r, w_r = rng.uniform(*region.v_r, 50), rng.uniform(*region.w_r, 50)
    lib_A, lib_B = model(e, v_r, w_r)
    sc = sp.Symbol("sinc_e_theta")  # sin(x)/x, given its limit 1 at x = 0 (not numpy's sinc)
    safe = np.where(e[:, 2] == 0.0, 1.0, np.sin(e[:, 2]) / np.where(e[:, 2] == 0.0, 1.0, e[:, 2]))
    for sym, lib in ((A, lib_A), (B, lib_B)):
        f = sp.lambdify((ex, ey, eth, vr, wr, sc), sym.subs(sp.sin(eth) / eth, sc), "numpy")
        ours = np.array([np.asarray(f(*row, a, b, c), dtype=float)
                         for row, a, b, c in zip(e, v_r, w_r, safe, strict=True)])
        # same formula, evaluated by numpy both ways: round-off only
        np.testing.assert_allclose(lib, ours, rtol=0, atol=1e-14)


def test_pdc_model_is_eq11_under_feedforward_plus_feedback(rng):
    # v = v_r cos e_theta + v_b, w = w_r + w_b in eq. (11) gives A e + B u_b, sinc = sin x / x
    rhs = _eq11(vr * sp.cos(eth) + vb, wr + wb)
    A = sp.Matrix([[0, wr, 0], [-wr, 0, vr * sp.sin(eth) / eth], [0, 0, 0]])
    B = sp.Matrix([[-1, ey], [0, -ex], [0, -1]])
    assert sp.simplify(rhs - (A * sp.Matrix([ex, ey, eth]) + B * sp.Matrix([vb, wb]))) == \
        sp.zeros(3, 1)
    _same_as_library(A, B, pdc_error_model, rng)


def test_literal_substitution_of_eq12_into_eq11(rng):
    # eq. (12) in (11), with u_k = (k_x, k_y, k_theta) as input as eq. (13) states
    v_d = vr * sp.cos(eth) + kx * ex
    w_d = wr + ky * vr * ey + kt * vr * sp.sin(eth)
    rhs = sp.expand(_eq11(v_d, w_d))
    A = sp.Matrix([[0, wr, 0], [-wr, 0, vr * sp.sin(eth) / eth], [0, 0, 0]])
    B = sp.Matrix([[-ex, vr * ey**2, vr * ey * sp.sin(eth)],
                   [0, -vr * ex * ey, -vr * ex * sp.sin(eth)],
                   [0, -vr * ey, -vr * sp.sin(eth)]])
    model = A * sp.Matrix([ex, ey, eth]) + B * sp.Matrix([kx, ky, kt])
    assert sp.simplify(rhs - model) == sp.zeros(3, 1)
    # the print's B[0, 1] = v_r (instead of v_r e_y^2) does not follow from the substitution
    assert sp.simplify(sp.diff(rhs[0], ky) - vr) != 0
    # every entry of the derived B vanishes at e = 0: the gains act only at second order
    assert B.subs({ex: 0, ey: 0, eth: 0}) == sp.zeros(3, 3)
    _same_as_library(A, B, literal_error_model, rng)  # and the library uses these matrices


def test_library_models_equal_the_nonlinear_dynamics(rng):
    region = Region()
    e = _random_errors(rng, region, 200)
    v_r = rng.uniform(*region.v_r, 200)
    w_r = np.full(200, -0.25)
    u = rng.normal(size=(200, 2))
    A, B = pdc_error_model(e, v_r, w_r)
    f = error_dynamics(e, v=v_r * np.cos(e[:, 2]) + u[:, 0], w=w_r + u[:, 1], v_r=v_r, w_r=w_r)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", A, e) + np.einsum("nij,nj->ni", B, u), f,
                               atol=1e-14)
    gains = KanayamaGains(kx=2.0, ky=1.0, ktheta=2.0)
    ref = _ref(v_r, w_r)
    v, w = Kanayama(gains)(0.0, e, ref)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", kanayama_error_model(e, v_r, w_r, gains),
                                         e),
                                   error_dynamics(e, v=v, w=w, v_r=v_r, w_r=w_r), atol=1e-14)
    k = rng.normal(size=(200, 3))
    A, B = literal_error_model(e, v_r, w_r)
    ctrl_v = v_r * np.cos(e[:, 2]) + k[:, 0] * e[:, 0]
    ctrl_w = w_r + v_r * (k[:, 1] * e[:, 1] + k[:, 2] * np.sin(e[:, 2]))
    np.testing.assert_allclose(np.einsum("nij,nj->ni", A, e) + np.einsum("nij,nj->ni", B, k),
                               error_dynamics(e, v=ctrl_v, w=ctrl_w, v_r=v_r, w_r=w_r), atol=1e-14)


def _ref(v_r, w_r):
    from formation_lib.reference.curves import ReferenceState
    n = len(v_r)
    z = np.zeros(n)
    return ReferenceState(z, z, z, np.asarray(v_r, float), np.asarray(w_r, float), z, z)


# --- rules and exactness ------------------------------------------------------------------------


def test_rule_counts():
    # three varying premises -> 8 rules (the paper's "r = 3" is the premise count)
    assert pdc_rules(Region()).n_rules == 8
    assert pdc_rules(Region(w_r=(-0.3, 0.3))).n_rules == 16
    assert literal_rules(LiteralSpec()).n_rules == 32


def test_blended_pdc_model_equals_the_nonlinear_one_on_random_points(rng):
    region = Region(w_r=(-0.3, 0.1))
    rules = pdc_rules(region)
    e = _random_errors(rng, region, 400)
    v_r = rng.uniform(*region.v_r, 400)
    w_r = rng.uniform(*region.w_r, 400)
    z = pdc_premises(e, v_r, w_r)
    assert rules.inside(z).all()
    from formation_lib.control.pdc import _pdc_vertices
    A_v, B_v = _pdc_vertices(rules)
    A, B = pdc_error_model(e, v_r, w_r)
    np.testing.assert_allclose(rules.blend(z, A_v), A, atol=1e-13)  # round-off of 16 products
    np.testing.assert_allclose(rules.blend(z, B_v), B, atol=1e-13)


def test_blended_kanayama_and_literal_models_are_exact(rng):
    from formation_lib.control.kanayama_lmi import _kanayama_A, kanayama_rules
    from formation_lib.control.literal import _literal_B
    region = Region()
    gains = KanayamaGains(kx=2.0, ky=1.0, ktheta=2.0)
    rules = kanayama_rules(region, gains)
    e = _random_errors(rng, region, 300)
    v_r = rng.uniform(*region.v_r, 300)
    z = kanayama_premises(e, v_r, -0.25, gains)
    assert rules.inside(z).all()
    np.testing.assert_allclose(rules.blend(z, _kanayama_A(rules.vertices, gains)),
                               kanayama_error_model(e, v_r, -0.25, gains), atol=1e-13)
    spec = LiteralSpec()
    lrules = literal_rules(spec)
    zl = literal_premises(e, spec.v_r)
    _, B = literal_error_model(e, spec.v_r, spec.w_r)
    np.testing.assert_allclose(lrules.blend(zl, _literal_B(lrules.vertices, spec.v_r)), B,
                               atol=1e-13)


# --- reading 3: PDC -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def pdc():
    return design_pdc(PdcSpec())


@pytest.fixture(scope="module")
def kan():
    return design_kanayama_lmi(KanayamaLmiSpec())


def _stability_margins(design, A, B):
    """Tanaka-Wang blocks recomputed here from X and F (not with the library's builder)."""
    X, F, a = design.X, design.F, design.alpha
    out = []
    for i, j in itertools.combinations_with_replacement(range(len(A)), 2):
        def g(p, q):
            M = F[q] @ X
            return A[p] @ X + X @ A[p].T - B[p] @ M - M.T @ B[p].T
        G = (g(i, j) + g(j, i)) / 2 + 2 * a * X
        out.append(np.linalg.eigvalsh(G).max())
    return np.array(out)


def test_pdc_certificate_blocks_have_the_right_sign(pdc):
    from formation_lib.control.pdc import _pdc_vertices
    A, B = _pdc_vertices(pdc.rules)
    worst = _stability_margins(pdc, A, B)
    assert len(worst) == 8 + 28  # every rule and every pair i < j
    assert worst.max() <= -0.5 * pdc.spec.margin  # imposed margin, minus solver tolerance
    fams = pdc.min_margin_by_family()
    for fam in ("stability (18), rule", "stability (18), rule pair", "initial condition (19)",
                "input bound (20)", "output bound (21)"):
        assert fams[fam] >= 0.5 * pdc.spec.margin  # as above
    e0 = np.array(pdc.spec.initial_error)
    assert e0 @ pdc.P @ e0 < 1.0
    # (21): the level set lies in the box, sqrt(X_kk) being the ellipsoid's extent along e_k
    assert np.all(np.sqrt(np.diag(pdc.X)) < pdc.region.half_widths)
    # (20): the feedback part of each wheel reference stays under mu on the ellipsoid
    for F in pdc.F:
        for s in (1.0, -1.0):
            row = np.array([1.0, s * pdc.spec.robot.L]) @ F
            assert np.sqrt(row @ pdc.X @ row) < pdc.mu
    assert pdc.status == "optimal" and pdc.solver == "CLARABEL"


def test_pdc_linearisation_decays_at_least_at_the_certified_rate(pdc):
    # V' <= -2 alpha V near e = 0 forces Re(eig(J)) <= -alpha for every covered (v_r, w_r)
    for v_r in SPEEDS:
        eig = np.linalg.eigvals(closed_loop_jacobian(pdc.controller(), v_r, -0.25))
        assert eig.real.max() <= -pdc.alpha + 1e-6  # central-difference error ~1e-10


def _inside_level_set(rng, design, n):
    """Points uniformly spread in the ellipsoid e^T P e <= 0.98 (e = chol(X) u, |u| <= 1)."""
    u = rng.normal(size=(n, 3))
    u *= (rng.uniform(0.2, 0.98, n) ** (1 / 3) / np.linalg.norm(u, axis=1))[:, None]
    return u @ np.linalg.cholesky(design.X).T


@pytest.mark.parametrize("which", ["pdc", "kan"])
def test_lyapunov_decreases_at_the_certified_rate(which, request, rng):
    design = request.getfixturevalue(which)
    per_speed = 6
    e0 = _inside_level_set(rng, design, per_speed * len(SPEEDS))
    assert design.certifies(e0).all()
    speeds = np.repeat(SPEEDS, per_speed)
    ref = circle(radius=speeds / 0.25, speed=speeds)
    dt = 5e-3
    res = simulate(ref, controller=design.controller(), t_final=8.0, dt=dt, initial_error=e0,
                   dynamics=False, wheel_limit=15.0)
    e = res.posture_error
    V = design.lyapunov(e)
    ratio = V[1:] / V[:-1]
    # certified V' <= -2 alpha V over each step; 1e-7 covers RK4 error at dt = 5 ms
    assert np.all(ratio <= np.exp(-2 * design.alpha * dt) * (1 + 1e-7))
    assert design.region.contains(e).all()  # the trajectory stays where the model is exact
    assert not res.saturated.any()  # the input bound (20) keeps the wheels under 15 rad/s


def test_uncertified_start_is_reported(pdc, kan):
    for d in (pdc, kan):
        # near a corner of the box: inside the region, outside the inscribed ellipsoid
        edge = 0.95 * d.region.half_widths
        assert d.lyapunov(edge) > 1.0 and d.region.contains(edge)
        assert not d.certifies(edge)
        assert d.certifies(np.array(d.spec.initial_error))
        assert not d.certifies(np.zeros(3), v_r=1.5)  # reference speed outside the region


def test_pdc_controller_is_vectorised_and_feeds_forward(pdc):
    ctrl = pdc.controller()
    ref = _ref(np.array([0.2, 0.5, 0.8]), np.full(3, -0.25))
    v, w = ctrl(0.0, np.zeros((3, 3)), ref)
    np.testing.assert_allclose(v, ref.v)  # zero error: pure feed-forward
    np.testing.assert_allclose(w, ref.w)
    e = np.array([[0.1, -0.2, 0.05], [0.0, 0.3, -0.1], [-0.2, 0.0, 0.2]])
    v, w = ctrl(0.0, e, ref)
    for k in range(3):
        vk, wk = ctrl(0.0, e[k:k + 1], _ref(ref.v[k:k + 1], ref.w[k:k + 1]))
        assert (v[k], w[k]) == pytest.approx((vk[0], wk[0]), abs=1e-15)  # no cross-robot mixing
    assert isinstance(ctrl, PdcController)


def test_design_is_deterministic_and_cached(monkeypatch):
    # two solves, not a solve and its copy from the suite's disk cache (tests/conftest.py)
    monkeypatch.delenv("FORMATION_LIB_CACHE_DIR", raising=False)
    spec = PdcSpec(alpha=0.12)
    a = design_pdc.__wrapped__(spec)
    b = design_pdc.__wrapped__(spec)
    np.testing.assert_allclose(a.F, b.F, atol=1e-9, rtol=0)  # the 1e-9
    np.testing.assert_allclose(a.X, b.X, atol=1e-9, rtol=0)
    assert design_pdc(spec) is design_pdc(spec)
    assert not design_pdc(spec).F.flags.writeable


def test_infeasible_input_bound_raises_and_names_the_family():
    # mu = 0.05 m/s of feedback cannot take e_y = -0.5 m back within the certified ellipsoid
    with pytest.raises(LmiInfeasibleError, match=r"input bound \(20\)") as info:
        design_pdc(PdcSpec(mu=0.05))
    assert isinstance(info.value, RuntimeError)
    with pytest.raises(LmiInfeasibleError, match=r"input bound \(20\)"):
        design_kanayama_lmi(KanayamaLmiSpec(mu=0.05, kx_grid=(2.0,), ky_grid=(1.0,),
                                            ktheta_grid=(2.0,)))


def test_bad_specs_raise_value_error():
    with pytest.raises(ValueError, match="leaves no room"):
        PdcSpec(wheel_limit=5.0)  # feed-forward alone needs 6.58 rad/s at v_r = 0.8 m/s
    with pytest.raises(ValueError, match=r"etheta must lie in \(0, pi\)"):
        Region(etheta=4.0)
    with pytest.raises(ValueError, match="v_r"):
        Region(v_r=(0.0, 0.5))
    with pytest.raises(ValueError, match="alpha"):
        PdcSpec(alpha=-0.1)
    with pytest.raises(ValueError, match="initial_error"):
        PdcSpec(initial_error=(0.0, 1.0))


# --- reading 2: Kanayama with certified gains ---------------------------------------------------


def test_kanayama_lmi_certificate(kan):
    from formation_lib.control.kanayama_lmi import _kanayama_A
    A = _kanayama_A(kan.rules.vertices, kan.gains)
    for Am in A:  # recomputed here: X A^T + A X + 2 alpha X < 0 at every vertex
        assert np.linalg.eigvalsh(Am @ kan.X + kan.X @ Am.T + 2 * kan.alpha * kan.X).max() \
            <= -0.5 * kan.spec.margin  # imposed margin, minus solver tolerance
    assert kan.alpha > 0
    finite = [a for _, a in kan.grid_alpha if np.isfinite(a)]
    assert kan.alpha == max(finite)  # the grid's best point was kept
    assert kan.min_margin_by_family()["input bound (20)"] > 0
    # (19), (21) and (20) recomputed here from X and the gains, not from the library's blocks:
    # e0 inside the ellipsoid; the ellipsoid inside the region; and on it the feedback part of
    # each wheel reference, g^T e with g = (k_x, +-L v_r k_y, +-L v_r k_theta sinc e_theta),
    # below mu at every vertex of (v_r, sinc e_theta) (g^T X g is convex in each)
    e0 = np.array(kan.spec.initial_error)
    assert e0 @ kan.P @ e0 < 1.0
    assert np.all(np.sqrt(np.diag(kan.X)) <= kan.region.half_widths)
    g, L = kan.gains, kan.spec.robot.L
    sinc_lo = np.sin(kan.region.etheta) / kan.region.etheta
    for v in kan.region.v_r:
        for sc in (sinc_lo, 1.0):
            for sign in (1.0, -1.0):
                row = np.array([g.kx, sign * L * v * g.ky, sign * L * v * g.ktheta * sc])
                assert np.sqrt(row @ kan.X @ row) < kan.mu


# --- reading 1: paper-literal -------------------------------------------------------------------


@pytest.fixture(scope="module")
def verdict():
    return literal_verdict(LiteralSpec())


@pytest.mark.xdist_group("pdc[literal]")  # its own work unit: ~18 s of solves (conftest.py)
def test_literal_reading_verdict(verdict):
    spec = verdict.spec
    assert verdict.n_rules == 32
    assert verdict.B0_norm == 0.0
    # open loop at e = 0: eigenvalues 0 and +-j w_r
    np.testing.assert_allclose(sorted(verdict.A0_eigenvalues.imag), [spec.w_r, 0, -spec.w_r],
                               atol=1e-12)
    assert verdict.diagonal_feasible  # (18) as printed: each vertex stable with its own gain
    assert not verdict.cross_feasible  # cross terms: impossible, see the next test
    assert verdict.cross_max_margin <= 1e-6  # theory: sup of the margin is 0; solver slack
    # the exact closed loop's Jacobian at 0 is the open-loop A(0), whatever the gains
    A0, _ = literal_error_model(np.zeros(3), spec.v_r, spec.w_r)
    np.testing.assert_allclose(verdict.jacobian, A0, atol=1e-6)  # central differences, h = 1e-6
    assert abs(verdict.max_real_part) < 1e-6
    assert verdict.converged is False
    assert verdict.late_peak_position_error > 10 * 4e-3


def test_literal_blend_at_zero_has_no_input_matrix():
    # with exact memberships, sum_m h_m(z(0)) B_m = B(0) = 0, so every PDC blend of the
    # Tanaka-Wang conditions at e = 0 reduces to A(0) X + X A(0)^T, whose (3, 3) entry is 0:
    # it cannot be negative definite, which is why the cross-term LMIs are infeasible
    from formation_lib.control.literal import _literal_B
    spec = LiteralSpec()
    rules = literal_rules(spec)
    z0 = literal_premises(np.zeros(3), spec.v_r)
    np.testing.assert_allclose(rules.blend(z0, _literal_B(rules.vertices, spec.v_r)), 0.0,
                               atol=1e-15)
    A0, _ = literal_error_model(np.zeros(3), spec.v_r, spec.w_r)
    X = np.random.default_rng(0).normal(size=(3, 3))
    X = X @ X.T + np.eye(3)
    assert (A0 @ X + X @ A0.T)[2, 2] == 0.0


# --- factory and the full loop --------------------------------------------------------------------


def test_make_controller_names():
    assert CONTROLLER_NAMES == ("kanayama", "kanayama-lmi", "pdc", "paper-literal")
    assert isinstance(make_controller("kanayama"), Kanayama)
    assert isinstance(make_controller("pdc"), PdcController)
    assert isinstance(make_controller("pdc", ex=0.75, v_r=[0.2, 0.8]), PdcController)
    assert isinstance(make_controller("paper-literal"), LiteralPdcController)
    with pytest.raises(ValueError, match="accepted names: kanayama, kanayama-lmi, pdc"):
        make_controller("fuzzy")
    with pytest.raises(ValueError, match="unknown option"):
        make_controller("pdc", gain=3)
    # an input bound too small for the requested rate: the largest certifiable rate below it
    # (0.0756 1/s measured; bisection to 1e-3 1/s), still certified from the paper's start.
    # mu = 0.08: its boundary solve is accurate (at 0.04-0.07 and 0.1 CLARABEL returns
    # optimal_inaccurate there and the design is made one step down; before lmi's
    # FALLBACK_STATUSES an SCS fallback first spent 24-94 s on it); the step down is tested by
    # itself below, on a boundary made to fail
    tight = make_controller("pdc", mu=0.08)
    assert tight.certification.certified and 0.0 < tight.design.alpha < 0.15
    assert "requested 0.15 1/s, certified" in str(tight.certification)
    assert tight.design.spec.mu == 0.08  # the bound imposed is the one requested
    # a start outside the region's error box (|e_y| <= 0.75 m): designed without (19), said so
    outside = make_controller("pdc", initial_error=(0.0, -0.9, 0.0))
    assert not outside.certification.certified
    assert "not certified from this initial error" in str(outside.certification)
    assert outside.design.spec.initial_error is None
    # a request no design can meet raises with the reason: the feed-forward alone (v_r up to
    # 0.8 m/s, R = 0.15 m) needs more than 5 rad/s
    with pytest.raises(ValueError, match="wheel_limit = 5.0 rad/s leaves no room"):
        make_controller("pdc", wheel_limit=5.0)


def test_largest_rate_steps_down_when_the_boundary_solve_fails(monkeypatch):
    # adaptive._pdc_largest: the objective solve at the bisection's last feasible rate may come
    # back inaccurate (it does at mu = 0.05: CLARABEL's optimal_inaccurate); the design is made one
    # tolerance lower. The failure is made here, at mu = 0.08, whose boundary solve succeeds.
    from formation_lib.control import adaptive
    from formation_lib.control.lmi import LmiError

    spec = PdcSpec(mu=0.08)
    made = adaptive._pdc_largest(spec, 0.15)
    tried = []

    def fails_at_the_boundary(s):
        tried.append(s.alpha)
        if s.alpha == made.alpha:
            raise LmiError("optimal_inaccurate (made by the test)")
        return design_pdc(s)

    monkeypatch.setattr(adaptive, "design_pdc", fails_at_the_boundary)
    lower = adaptive._pdc_largest(spec, 0.15)
    assert tried == [made.alpha, made.alpha - adaptive.ALPHA_TOL]
    assert lower.alpha == made.alpha - adaptive.ALPHA_TOL  # the same bisection, one step down
    assert lower.certification(np.array([[0.0, -0.5, 0.0]])).certified


def _settling_time(t, pos, tol=4e-3):
    outside = np.nonzero(pos > tol)[0]
    if len(outside) == 0:
        return 0.0
    return float(t[outside[-1] + 1]) if outside[-1] + 1 < len(t) else np.inf


@pytest.mark.parametrize("name", ["kanayama-lmi", "pdc"])
def test_full_loop_converges_from_the_papers_initial_error(name):
    # paper, Fig. 8: from (0, -0.5, 0) the error converges to about 4e-3 m (about 2.5 s of
    # wall time at dt = 5 ms, whose RK4 error is far below 4e-3 m on 1-s time constants)
    res = simulate(circle(), controller=make_controller(name), t_final=25.0, dt=5e-3,
                   initial_error=(0.0, -0.5, 0.0), wheel_limit=15.0, dynamics=True,
                   record_every=4)
    pos = res.position_error[:, 0]
    assert _settling_time(res.time, pos) < 20.0
    assert pos[-1] < 4e-3
    # empirical, not certified: (20) bounds the kinematic wheel *references*; the PID-driven
    # wheels follow them with a small overshoot (observed peaks 5-6 rad/s)
    assert np.abs(res.wheel_speed).max() < 15.0


def test_decay_rate_search_names_the_bound_that_makes_it_infeasible():
    # regression (review): the bisection used to blame "stability" whatever the cause; an input
    # bound of 0.1 mm/s cannot hold e(0) = (0, -0.5, 0) inside the certified set
    from formation_lib.control.pdc import max_decay_rate

    with pytest.raises(LmiInfeasibleError) as info:
        max_decay_rate(PdcSpec(mu=1e-4))
    assert "input bound (20)" in (info.value.family or "")
