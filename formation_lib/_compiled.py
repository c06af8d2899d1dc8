"""The compiled engine's contract: what a reference or a controller hands the kernel.

The engine (:mod:`formation_lib.sim.engine`) never imports a reference or a controller. It asks
the object for its compiled form, ``obj.compiled_form(...)``, and runs the numpy simulator when
the object has none (the method is missing or returns ``None``). Adding a built-in curve
touches its own module (``closed_form``), :data:`CURVE_KIND`, the equations
(:mod:`formation_lib.sim._equations`: its function and its branch in ``curve``) and the
vectorised kernel (its branch in ``_vkernel._curve`` and ``part_block``, its angle range in
``_vkernel.angle_bound``); a built-in law its module, :data:`CONTROLLER_KIND` and
``_eq_laws.law``; never the dispatcher. A user's own law or curve
(:func:`formation_lib.custom_law`, :func:`formation_lib.custom_curve`) touches nothing here:
:mod:`formation_lib.sim._custom` compiles a copy of the kernels with it inlined. This module
holds the numbers both sides must agree on (the row's columns ``R_*`` by name); it is the
lowest layer and imports nothing of the library.

Reference rows
--------------
Each robot is one row of :data:`ROW` floats: ``0`` curve kind (:data:`CURVE_KIND`), ``1-5`` the
curve's parameters (``ParametricCurve.closed_form``), ``6`` follower mode (:data:`FOLLOW`: 0 for
a robot that tracks the curve itself), ``7`` the offset ``d`` [m], ``8-11`` ``l0, phi0, l1,
phi1`` (slots before and after a formation change; equal for a constant formation), ``12``
``t_start`` [s], ``13`` duration [s] of the change.

Controller tables
-----------------
:class:`CompiledController`: ``kind`` (:data:`CONTROLLER_KIND`), per-robot Kanayama gains
``(n, 3)``, and for the fuzzy laws the premise box (``lo``, ``hi``, ``varies``), the rules'
vertex bits and the rule gains ``F``.
"""

from __future__ import annotations

import itertools
import weakref
from typing import NamedTuple

import numpy as np

__all__ = ["ROW", "CURVE_KIND", "FOLLOW", "CONTROLLER_KIND", "CompiledReference",
           "CompiledController", "Unsupported", "CUSTOM_CURVE", "CUSTOM_LAW", "USER_CURVES",
           "register_user_curve"]

ROW = 14
# the row's columns by name (the kernels and the compiled forms read and write them by these
# names only; numba reads module-level ints as compile-time constants)
R_KIND = 0
R_CURVE = 1  # first of the curve's 5 parameters (ParametricCurve.closed_form)
R_FOLLOW = 6
R_D = 7
R_L0, R_PHI0, R_L1, R_PHI1 = 8, 9, 10, 11
R_T_START, R_DURATION = 12, 13
CURVE_KIND = {"circle": 0.0, "line": 1.0, "lemniscate": 2.0}
FOLLOW = {None: 0.0, "offset": 1.0, "rigid": 2.0, "direct": 3.0}
CONTROLLER_KIND = {"kanayama": 0, "pdc": 1, "paper-literal": 2}
# user functions (formation_lib.custom_law / custom_curve): not in the dicts above, which list
# the built-in kinds. A user curve's row holds CUSTOM_CURVE in column R_KIND, its parameters (or,
# for more than CURVE_SLOTS of them, the address of their array) from R_CURVE, and in
# R_CUSTOM_ID the key of its function in formation_lib.sim._custom's registry; a user law is
# CUSTOM_LAW, its per-robot parameters in the gains rows (CompiledController.custom says how).
CUSTOM_CURVE = 3.0
CUSTOM_LAW = 3
CURVE_SLOTS = 4
R_CUSTOM_ID = R_CURVE + CURVE_SLOTS


USER_CURVES: weakref.WeakValueDictionary = weakref.WeakValueDictionary()
"""User curves by the key their rows carry in :data:`R_CUSTOM_ID` (the engine finds a curve's
function here, also through stacks and formations, whose rows are copies of the curve's; weak:
a curve nothing else holds is forgotten)."""
_KEYS = itertools.count(1)


def register_user_curve(curve: object) -> float:
    """The key of a user curve in :data:`USER_CURVES` (a float, as rows store it)."""
    key = next(_KEYS)
    USER_CURVES[key] = curve
    return float(key)


class Unsupported(Exception):
    """The compiled engine cannot run this case (the message says why)."""


class CompiledReference(NamedTuple):
    """A reference as the kernel reads it."""

    rows: np.ndarray
    """(n, ROW) float rows, one per robot."""
    heading0: np.ndarray
    """(n,) initial headings of the integrated follower readings (0 where unused) [rad]."""


class CompiledController(NamedTuple):
    """A kinematic law as the kernel reads it."""

    kind: int
    gains: np.ndarray
    """(n, 3) Kanayama gains (ones for the fuzzy laws)."""
    lo: np.ndarray
    hi: np.ndarray
    varies: np.ndarray
    """(p,) premise box and 1.0 where a premise varies."""
    bits: np.ndarray
    """(n_rules, p) vertex bits of each rule, as floats."""
    F: np.ndarray
    """(n_rules, m, 3) rule gains."""
    custom: object = None
    """For a user law (``kind`` :data:`CUSTOM_LAW`): the
    :class:`formation_lib.control.custom.CustomLaw` and its (n, k) parameter rows (which the
    gains' addresses point into); None for the built-in laws."""


def no_tables() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Empty premise and rule tables for a law without rules (Kanayama)."""
    one = np.zeros(1)
    return one, one, one, np.zeros((1, 1)), np.zeros((1, 1, 1))
