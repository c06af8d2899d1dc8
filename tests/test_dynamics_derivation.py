"""An independent derivation of the reduced Lagrange dynamics (eqs. 8-9) with sympy.

The robot is written down from scratch: generalised coordinates ``q = (x, y, theta, phi_R,
phi_L)`` with ``(x, y)`` the wheel-axle midpoint, the chassis centre of mass a distance ``d``
ahead on the heading, two wheels of mass ``m_w`` at ``+-L`` to the sides that spin about the
axle (inertia ``I_w``) and turn with the robot about a diameter (inertia ``I_m``). The three
velocity constraints (no lateral slip of the midpoint, rolling without slip of each wheel) are
eliminated with a null-space basis ``q_dot = S(q) eta``; projecting the Euler-Lagrange
equations on ``S`` removes the constraint forces and leaves
``S^T (d/dt dT/dq_dot - dT/dq) = S^T B tau`` with ``B`` selecting the wheel angles.

None of this uses ``formation_lib``: the library's ``mass_matrix_entries`` and
``coriolis_entry`` are only compared with the result at the end.
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp
from sympy.physics import units

from formation_lib.robot import dynamics, params

T_SYM = sp.Symbol("t", real=True)
PARAMS = sp.symbols("R L d m_c m_w I_c I_w I_m", positive=True)
R, L, D, M_C, M_W, I_C, I_W, I_M = PARAMS
THETA_DOT = sp.Symbol("theta_dot", real=True)


def _point_kinetic_energy(mass, px, py):
    return mass * (px.diff(T_SYM) ** 2 + py.diff(T_SYM) ** 2) / 2


@pytest.fixture(scope="module")
def derivation():
    """Reduced equations ``M-bar eta_dot + n(q, eta) = tau`` derived from the full Lagrangian."""
    t = T_SYM
    x, y, th, p_r, p_l = (sp.Function(n, real=True)(t) for n in ("x", "y", "th", "pR", "pL"))
    q = sp.Matrix([x, y, th, p_r, p_l])
    q_dot = q.diff(t)
    c, s = sp.cos(th), sp.sin(th)
    th_dot = th.diff(t)
    # The right wheel sits at -L along the robot's left-pointing axis (-sin, cos).
    kinetic = (
        _point_kinetic_energy(M_C, x + D * c, y + D * s)
        + I_C * th_dot**2 / 2
        + _point_kinetic_energy(M_W, x + L * s, y - L * c)
        + _point_kinetic_energy(M_W, x - L * s, y + L * c)
        + I_W * (p_r.diff(t) ** 2 + p_l.diff(t) ** 2) / 2
        # An axisymmetric wheel has the same inertia I_m about every diameter, so its yaw
        # energy does not depend on its spin angle.
        + 2 * I_M * th_dot**2 / 2
    )
    # Constraints A(q) q_dot = 0: lateral slip, right rolling, left rolling.
    a_matrix = sp.Matrix([
        [-s, c, 0, 0, 0],
        [c, s, L, -R, 0],
        [c, s, -L, 0, -R],
    ])
    e_r, e_l = (sp.Function(n, real=True)(t) for n in ("eR", "eL"))
    eta = sp.Matrix([e_r, e_l])
    s_matrix = sp.Matrix([
        [R / 2 * c, R / 2 * c],
        [R / 2 * s, R / 2 * s],
        [R / (2 * L), -R / (2 * L)],
        [1, 0],
        [0, 1],
    ])
    b_matrix = sp.Matrix([[0, 0], [0, 0], [0, 0], [1, 0], [0, 1]])
    euler_lagrange = sp.Matrix(
        [kinetic.diff(q_dot[i]).diff(t) - kinetic.diff(q[i]) for i in range(5)]
    )
    q_ddot_sub = s_matrix * eta.diff(t) + s_matrix.diff(t) * eta
    reduced = s_matrix.T * euler_lagrange
    # Second derivatives first, so that the first-derivative substitution cannot touch them.
    reduced = reduced.subs({q.diff(t, 2)[i]: q_ddot_sub[i] for i in range(5)})
    reduced = reduced.subs({q_dot[i]: (s_matrix * eta)[i] for i in range(5)})
    # expanded, not simplified (4 of the fixture's 6.5 CPU s): the inertia and velocity terms
    # taken from it are simplified below, and every comparison simplifies its difference
    reduced = sp.expand(reduced)
    eta_dot = eta.diff(t)
    m_bar = sp.simplify(reduced.jacobian(eta_dot))
    rest = sp.simplify(reduced - m_bar * eta_dot)
    # Plain symbols for the comparisons, so that no function of t is left in the results.
    er, el, th_s = sp.symbols("eta_R eta_L theta", real=True)
    plain = {e_r: er, e_l: el, th: th_s}
    kinetic_reduced = sp.simplify(
        kinetic.subs({q_dot[i]: (s_matrix * eta)[i] for i in range(5)}).subs(plain)
    )
    return {
        "T": kinetic_reduced,
        "A": a_matrix.subs(plain),
        "S": s_matrix.subs(plain),
        "B": b_matrix,
        "M": m_bar.subs(plain),
        "n": rest.subs(plain),
        "eta": sp.Matrix([er, el]),
    }


def _library_m_bar():
    m11, m12 = dynamics.mass_matrix_entries(*PARAMS)
    return sp.Matrix([[m11, m12], [m12, m11]])


def _library_v_bar(theta_dot):
    c = dynamics.coriolis_entry(R, L, D, M_C, theta_dot)
    return sp.Matrix([[0, c], [-c, 0]])


def _theta_dot(eta):
    return R * (eta[0] - eta[1]) / (2 * L)


def test_s_spans_the_admissible_velocities(derivation):
    # A S = 0 means every q_dot = S eta satisfies the three constraints; rank(A) = 3 and
    # rank(S) = 2 = 5 - 3 mean S spans all of them, so the projection loses no motion.
    a, s = derivation["A"], derivation["S"]
    assert sp.simplify(a * s) == sp.zeros(3, 2)
    assert a.subs(sp.Symbol("theta", real=True), 0.3).rank() == 3
    assert s.subs(sp.Symbol("theta", real=True), 0.3).rank() == 2
    # Torques act on the wheel angles only and project to themselves (B-bar = I).
    assert derivation["S"].T * derivation["B"] == sp.eye(2)


def test_derived_m_bar_equals_library(derivation):
    diff = sp.simplify(derivation["M"] - _library_m_bar())
    assert diff == sp.zeros(2, 2)


def test_m_bar_is_the_kinetic_energy_on_the_constraint_manifold(derivation):
    # T(q, S eta) is a quadratic form in eta; the inertia of the reduced equations must be
    # its matrix, which ties the projected equations back to the energy they came from.
    eta = derivation["eta"]
    quadratic = (eta.T * _library_m_bar() * eta)[0] / 2
    assert sp.simplify(derivation["T"] - quadratic) == 0


def test_derived_velocity_terms_equal_library_v_bar_times_eta(derivation):
    # V-bar is not unique as a matrix (any V' with V' eta = n works), so compare vectors.
    eta = derivation["eta"]
    library = _library_v_bar(_theta_dot(eta)) * eta
    assert sp.simplify(derivation["n"] - library) == sp.zeros(2, 1)


def test_derived_equations_do_not_depend_on_pose(derivation):
    # The robot's dynamics are invariant under planar rigid motions, so theta (and x, y, the
    # wheel angles) must drop out; a wrong wheel placement would leave theta behind.
    theta = sp.Symbol("theta", real=True)
    assert theta not in derivation["M"].free_symbols
    assert theta not in derivation["n"].free_symbols


def test_library_v_bar_is_skew_symmetric():
    v_bar = _library_v_bar(THETA_DOT)
    assert sp.simplify(v_bar + v_bar.T) == sp.zeros(2, 2)
    numeric = dynamics.coriolis_matrix(params.RobotParams(), np.array([-0.7, 0.0, 1.3]))
    # Exact: the library negates one entry to build the other.
    np.testing.assert_array_equal(numeric + np.swapaxes(numeric, -1, -2), 0.0)


def test_velocity_terms_do_no_work(derivation):
    # d/dt (eta^T M eta / 2) = eta^T (tau - n): the velocity terms must be powerless, or a
    # torque-free robot would gain or lose energy.
    eta = derivation["eta"]
    assert sp.simplify((eta.T * derivation["n"])[0]) == 0


def test_paper_v_bar_disagrees_with_derivation(derivation):
    eta = derivation["eta"]
    k = R**2 / (2 * L**2) * M_C * D * _theta_dot(eta)
    paper = sp.Matrix([[0, k], [k, 0]])
    diff = sp.simplify(derivation["n"] - paper * eta)
    assert diff != sp.zeros(2, 1)
    # The printed V-bar does work on the wheels, which no velocity term of a Lagrangian
    # system with workless constraints may do.
    assert sp.simplify((eta.T * paper * eta)[0]) != 0
    # Fixing only the L^2 -> L typo is not enough: the sign pattern is wrong as well.
    k_fixed = R**2 / (2 * L) * M_C * D * _theta_dot(eta)
    sign_only = sp.Matrix([[0, k_fixed], [k_fixed, 0]])
    assert sp.simplify(derivation["n"] - sign_only * eta) != sp.zeros(2, 1)


def test_paper_m_bar_agrees_with_derivation(derivation):
    # Eq. (9) as printed: m1 = m L^2 + I, m2 = m L^2 - I, m = m_c + 2 m_w, with the paper's I.
    m = M_C + 2 * M_W
    inertia = I_C + M_C * D**2 + 2 * M_W * L**2 + 2 * I_M
    k = R**2 / (4 * L**2)
    paper = sp.Matrix([
        [I_W + k * (m * L**2 + inertia), k * (m * L**2 - inertia)],
        [k * (m * L**2 - inertia), I_W + k * (m * L**2 + inertia)],
    ])
    assert sp.simplify(derivation["M"] - paper) == sp.zeros(2, 2)


# --- units -------------------------------------------------------------------------------------

KG, METRE, SECOND = units.kilogram, units.meter, units.second
_WITH_UNITS = {
    R: R * METRE, L: L * METRE, D: D * METRE,
    M_C: M_C * KG, M_W: M_W * KG,
    I_C: I_C * KG * METRE**2, I_W: I_W * KG * METRE**2, I_M: I_M * KG * METRE**2,
    THETA_DOT: THETA_DOT / SECOND,
}


def _has_unit(expr, unit) -> bool:
    """Whether ``expr``, with every symbol given its SI unit, is a pure number times ``unit``.

    Quantities are sympy atoms: the ratio to the expected unit is free of them exactly when
    every term of ``expr`` carries that unit (a sum of mixed units leaves some behind).
    """
    ratio = sp.simplify(sp.sympify(expr).subs(_WITH_UNITS) / unit)
    return not ratio.atoms(units.Quantity)


def test_unit_helper_detects_inhomogeneous_sums():
    # The checks below are only meaningful if a mixed-unit sum is caught.
    assert not _has_unit(M_C * D + I_C, KG * METRE**2)
    assert _has_unit(M_C * D**2 + I_C, KG * METRE**2)


def test_units_of_m_bar_entries_are_kg_m2():
    for entry in dynamics.mass_matrix_entries(*PARAMS):
        assert _has_unit(entry, KG * METRE**2)


def test_units_of_library_v_bar_entry_are_kg_m2_per_s():
    # V-bar eta must be a torque (kg m^2 / s^2) and eta is in rad/s.
    entry = dynamics.coriolis_entry(R, L, D, M_C, THETA_DOT)
    assert _has_unit(entry, KG * METRE**2 / SECOND)


def test_units_of_paper_v_bar_entry_are_wrong():
    paper_entry = R**2 / (2 * L**2) * M_C * D * THETA_DOT
    assert _has_unit(paper_entry, KG * METRE / SECOND)
    assert not _has_unit(paper_entry, KG * METRE**2 / SECOND)
