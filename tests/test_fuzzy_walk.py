"""The vectorised kernel's fuzzy laws (``_equations.fuzzy_tree``) against the scalar rule loop
(``_equations.fuzzy_rules``), law by law, on random errors and random rule tables (issue 18).

``fuzzy_tree`` walks the varying premises depth-first (the rule loop's products and sum order)
over tables laid out by ``_vkernel.fuzzy_tables`` (varying premises first, a row per path);
it takes sin(e_theta) as ``sin e_theta`` from the addition formulas, where the rule loop takes
``math.sin(atan2(.))``. Cheap: two small jitted loops, no simulation.
"""

from __future__ import annotations

import itertools
import math
from types import SimpleNamespace

import numpy as np
import pytest
from numba import njit

from formation_lib.sim import _vkernel
from formation_lib.sim._eq_laws import fuzzy_rules, fuzzy_tree
from formation_lib.sim._eq_memory import store
from formation_lib.sim._eq_trig import atan2_poly

# sin(atan2(se, ce)) and se differ by the rounding of |(ce, se)| = 1 (a few ulps); through
# the memberships (slopes <= 1 / box width >= 1/2 here) and gains ~1 that is <= 1e-15 on
# outputs ~1; 1e-13 leaves a factor 100 and a wrong rule, premise or order is >= 1e-3 off
ATOL = 1e-13


@njit
def _tree(kind, depth, e, tab):
    """fuzzy_tree at each row of e = (ex, ey, theta_r - theta, v_r, w_r), tables in tab."""
    out = np.empty((e.shape[0], 2))
    buf = np.empty(tab.shape[0])
    buf[:] = tab
    a = buf.ctypes.data
    w = 4 * _vkernel.N_PREMISES
    n = _vkernel.N_PREMISES
    for i in range(e.shape[0]):
        ce, se = math.cos(e[i, 2]), math.sin(e[i, 2])
        eth = atan2_poly(se, ce)
        z = (a, 0, n, 2 * n, 3 * n, w, depth)
        out[i, 0], out[i, 1] = fuzzy_tree(kind, e[i, 0], e[i, 1], eth, ce, se, e[i, 3],
                                          e[i, 4], z)
    return out


@njit
def _loop(kind, e, lo, hi, var, bits, F):
    """fuzzy_rules at each row of e, with the scalar kernel's tables (F: (rules, outputs, 3))."""
    out = np.empty((e.shape[0], 2))
    up = np.empty(8)
    z = (lo.ctypes.data, hi.ctypes.data, var.ctypes.data, bits.ctypes.data, F.ctypes.data,
         up.ctypes.data, lo.shape[0], bits.shape[0], F.shape[1])
    for i in range(e.shape[0]):
        ce, se = math.cos(e[i, 2]), math.sin(e[i, 2])
        eth = math.atan2(se, ce)
        out[i, 0], out[i, 1] = fuzzy_rules(kind, e[i, 0], e[i, 1], eth, ce, se, e[i, 3],
                                           e[i, 4], z)
    store(up.ctypes.data, 0, 0.0)  # keep the scratch alive past its raw uses
    return out


def _law(kind: int, varies: list[bool], rng):
    """Random SectorRules-style tables: boxes, bits in itertools.product order over the
    varying premises (1 for the others), gains F."""
    n_p = len(varies)
    lo = rng.uniform(-1.0, -0.2, n_p)
    hi = lo + rng.uniform(0.5, 2.0, n_p)
    var = np.array(varies, dtype=float)
    n_var = int(var.sum())
    bits = np.ones((2**n_var, n_p))
    bits[:, var != 0.0] = np.array(list(itertools.product((0, 1), repeat=n_var)))
    F = rng.standard_normal((2**n_var, 2 if kind == 1 else 3, 3))
    return SimpleNamespace(kind=kind, lo=lo, hi=hi, var=var, bits=bits, F=F)


def _depth(rules: np.ndarray) -> int:
    """The walk's depth fuzzy_tables chose, as the kernel reads it: F has 2^depth rows."""
    return int(rules.shape[0]).bit_length() - 1


@pytest.mark.parametrize("kind, varies", [
    (1, [False, True, True, True]),  # the default PDC design: w_r constant on a circle
    (1, [True, True, True, True]),
    (1, [True, False, True, False]),  # a walk deeper than the varying premises: zero rows
    (2, [True] * 5),
    (2, [True, True, False, True, True]),
])
def test_the_rule_walk_equals_the_rule_loop(kind, varies):
    rng = np.random.default_rng(len(varies) + 7 * kind + sum(varies))
    p = _law(kind, varies, rng)
    rules, premises = _vkernel.fuzzy_tables(p)
    tab = np.concatenate([premises.ravel(), rules.ravel()])
    e = np.column_stack([rng.uniform(-0.5, 0.5, (400, 2)), rng.uniform(-3.0, 3.0, 400),
                         rng.uniform(0.0, 1.0, 400), rng.uniform(-1.0, 1.0, 400)])
    walk = _tree(kind, _depth(rules), e, tab)
    loop = _loop(kind, e, p.lo, p.hi, p.var, p.bits, p.F)
    np.testing.assert_allclose(walk, loop, rtol=0, atol=ATOL)
