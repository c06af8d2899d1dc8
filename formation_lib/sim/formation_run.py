"""A formation in closed loop: leader and followers in one
:func:`~formation_lib.sim.simulate.simulate` call."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np

from formation_lib.reference.curves import circle
from formation_lib.reference.formation import FormationChange, FormationReference, FormationSpec
from formation_lib.sim.result import SimulationResult
from formation_lib.sim.simulate import simulate

__all__ = ["formation_initial_error", "simulate_formation"]


def formation_initial_error(names: Sequence[str], initial_error=None) -> np.ndarray:
    """Initial posture errors of every robot, shape (n, 3), from a flexible specification.

    Each robot's error ``(e_x [m], e_y [m], e_theta [rad])`` is in its own error frame (eq. 10)
    and the robot is placed by :func:`~formation_lib.robot.posture.pose_from_error`; the paper's
    ``(0, -0.5, 0)`` puts each robot 0.5 m to the *left* of its reference, facing the same way.

    Parameters
    ----------
    names : sequence of str
        Robot names (``FormationReference.names``).
    initial_error : None, array_like (3,) or (n, 3), or mapping name -> (3,)
        ``None``: zero for all; ``(3,)``: the same error for every robot; ``(n, 3)``: per robot;
        a mapping: the robots it names, the others zero (e.g. ``{"leader": (0, -0.5, 0)}``).
    """
    n = len(names)
    out = np.zeros((n, 3))
    if initial_error is None:
        return out
    if isinstance(initial_error, Mapping):
        for key, value in initial_error.items():
            if key not in names:
                raise ValueError(f"initial_error names robot {key!r}; robots are {tuple(names)}")
            e = np.asarray(value, dtype=float)
            if e.shape != (3,) or not np.all(np.isfinite(e)):
                raise ValueError(f"initial_error[{key!r}] must be 3 finite numbers (e_x [m], "
                                 f"e_y [m], e_theta [rad]), got {value!r}")
            out[list(names).index(key)] = e
        return out
    e = np.asarray(initial_error, dtype=float)
    if e.shape not in ((3,), (n, 3)) or not np.all(np.isfinite(e)):
        raise ValueError(f"initial_error must be finite with shape (3,) or ({n}, 3), got "
                         f"{np.shape(initial_error)}")
    return out + e


def simulate_formation(leader_reference=None, spec: FormationSpec | FormationChange | None = None,
                       controller: Callable | None = None, *, reading: str = "offset",
                       d: float | None = None, initial_heading="steady", initial_error=None,
                       **simulate_kwargs) -> SimulationResult:
    """Leader and followers in closed loop, in one :func:`~formation_lib.sim.simulate.simulate`
    call.

    Every robot has its own kinematic controller (one vectorised ``controller`` for all, e.g.
    :class:`~formation_lib.control.kanayama.Kanayama` or a PDC law) and its own dynamic loop; they
    share nothing but the leader's *reference*.

    Parameters
    ----------
    leader_reference : optional
        Default :func:`~formation_lib.reference.curves.circle` (radius 2 m, 0.5 m/s, clockwise).
    spec, reading, d, initial_heading
        As :class:`FormationReference`.
    controller : callable, optional
        Kinematic law ``(t, error, ref) -> (v_d, w_d)``; default Kanayama.
    initial_error
        As :func:`formation_initial_error`; e.g. :data:`PAPER_INITIAL_ERROR` for the paper's
        "with initial error" runs (every robot at ``(0, -0.5, 0)`` in its own error frame).
    **simulate_kwargs
        Passed on (``t_final``, ``dt``, ``wheel_limit``, ``dynamics``, ``record_every``, ...).
    """
    leader_reference = circle() if leader_reference is None else leader_reference
    ref = FormationReference(leader_reference, spec, reading=reading, d=d,
                             initial_heading=initial_heading)
    e0 = formation_initial_error(ref.names, initial_error)
    return simulate(ref, controller, initial_error=e0, **simulate_kwargs)
