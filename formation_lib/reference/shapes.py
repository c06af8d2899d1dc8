"""Larger and changing formations: slot factories, leader-of-leader chains, safety distance.

Slots are given in the **leader's frame** as ``(forward [m], left [m])`` offsets of each
follower's SBC point from the leader reference's axle midpoint, and converted to the
separation-bearing pairs of :class:`~formation_lib.reference.formation.FormationSpec` by
:func:`spec_from_offsets` (``l = |offset|``, ``phi = atan2(left, forward)``, counter-clockwise
from the leader's heading, the convention of :mod:`formation_lib.reference.formation`).

The factories number followers ``F1, F2, ...`` from the front of the formation backwards,
alternating left then right where a row has two places:

* :func:`wedge` (V): two arms trailing behind the leader at ``+-half_angle`` from straight
  behind;
* :func:`line_abreast`: everyone beside the leader, on one line across its heading;
* :func:`column`: everyone straight behind the leader;
* :func:`diamond`: 4 robots (tip, two sides, tail), 5 (the same with a robot at the centre) or
  7 (two diamonds nose to tail, sharing the middle vertex).

A *leader-of-leader chain* (:class:`ChainReference`) attaches followers to a follower: each link is
a :class:`~formation_lib.reference.formation.FormationReference` whose leader is one robot of the
references built before it (:class:`RobotOfReference`), so errors of the reference geometry, not of
the robots, propagate down the chain (every reference is still built from references, never from
measured poses).

Safety distance
---------------
:func:`footprint_radius` is the radius of the smallest disc about the axle midpoint that holds
the chassis and both wheels as :func:`formation_lib.viz.plotting.draw_robot` draws them
(``max(hypot(R, L), d + R)``: 0.765 m for Fukao's robot). Two robots whose axle midpoints are
closer than :func:`safety_distance` ``= 2 footprint_radius`` (1.53 m) may touch;
:func:`formation_lib.analysis.metrics.min_inter_robot_distance` below it flags a possible collision.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from formation_lib.checks import POSITIVE, choice, integer, real
from formation_lib.reference.curves import ReferenceState
from formation_lib.reference.formation import FormationChange, FormationReference, FormationSpec
from formation_lib.robot.params import RobotParams

__all__ = [
    "SHAPES",
    "footprint_radius",
    "safety_distance",
    "spec_from_offsets",
    "slot_offsets",
    "wedge",
    "line_abreast",
    "column",
    "diamond",
    "make_shape",
    "RobotOfReference",
    "ChainReference",
]

SHAPES = ("wedge", "line_abreast", "column", "diamond")
"""Names accepted by :func:`make_shape`."""

_FIELDS = ("x", "y", "theta", "v", "w", "v_dot", "w_dot")


def footprint_radius(robot: RobotParams | None = None) -> float:
    """Radius [m] of the disc about the axle midpoint holding chassis and wheels.

    The wheels span ``+-R`` along and ``+-L`` across the axle; the chassis' nose reaches
    ``d + R`` ahead (the outline of :func:`formation_lib.viz.plotting.draw_robot`).
    """
    p = RobotParams() if robot is None else robot
    return float(max(math.hypot(p.R, p.L), p.d + p.R))


def safety_distance(robot: RobotParams | None = None) -> float:
    """Axle-midpoint distance [m] below which two robots' footprint discs overlap."""
    return 2.0 * footprint_radius(robot)


def _robots(n_robots: int, allowed: Sequence[int] | None = None) -> int:
    n = integer("n_robots (leader included)", n_robots, low=2)
    return n if allowed is None else choice("n_robots", n, allowed)


def spec_from_offsets(offsets: np.ndarray | Sequence[Sequence[float]]) -> FormationSpec:
    """Separation-bearing slots from SBC-point offsets in the leader's frame.

    Parameters
    ----------
    offsets : array_like, shape (n_followers, 2)
        ``(forward [m], left [m])`` of each follower's slot, seen from the leader reference's
        axle midpoint with the leader heading along +forward; none at the origin.

    Returns
    -------
    FormationSpec
        ``l = hypot(forward, left)`` [m], ``phi = atan2(left, forward)`` [rad].

    Raises
    ------
    ValueError
        Wrong shape, non-finite values, a slot at the leader's axle midpoint, or two equal
        slots (from :class:`FormationSpec`).
    """
    arr = np.asarray(offsets, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 1:
        raise ValueError(f"offsets must have shape (n_followers, 2), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("offsets must be finite")
    sep = np.hypot(arr[:, 0], arr[:, 1])
    if np.any(sep <= 0.0):
        k = int(np.argmin(sep))
        raise ValueError(f"offsets: follower F{k + 1}'s slot is the leader's axle midpoint; "
                         "every slot needs l > 0 m")
    return FormationSpec(tuple((float(s), float(math.atan2(y, x)))
                               for s, (x, y) in zip(sep, arr, strict=True)))


def slot_offsets(spec: FormationSpec) -> np.ndarray:
    """Inverse of :func:`spec_from_offsets`: ``(forward, left)`` [m], shape (n_followers, 2)."""
    return np.stack((spec.l * np.cos(spec.phi), spec.l * np.sin(spec.phi)), axis=-1)


def _sides(n_followers: int) -> list[tuple[int, float]]:
    """``(rank, side)`` of followers in order: ranks 1, 1, 2, 2, ..., sides +1, -1 (left first)."""
    return [(k // 2 + 1, 1.0 if k % 2 == 0 else -1.0) for k in range(n_followers)]


def wedge(n_robots: int = 5, spacing: float = 2.5, half_angle_deg: float = 45.0
          ) -> FormationSpec:
    """V formation: arms trailing behind the leader, left and right alternately.

    Parameters
    ----------
    n_robots : int, >= 2
        Robots including the leader (5 and 7 give two full arms of 2 and 3).
    spacing : float, > 0
        Distance [m] between neighbours along an arm.
    half_angle_deg : float, in (0, 90)
        Angle [deg] of each arm from straight behind the leader.
    """
    n = _robots(n_robots)
    s = real("spacing", spacing, POSITIVE, "m")
    if not isinstance(half_angle_deg, int | float) or not 0.0 < half_angle_deg < 90.0:
        raise ValueError(f"half_angle_deg must be in (0, 90) deg, got {half_angle_deg!r}")
    a = math.radians(half_angle_deg)
    return spec_from_offsets([(-k * s * math.cos(a), side * k * s * math.sin(a))
                              for k, side in _sides(n - 1)])


def line_abreast(n_robots: int = 5, spacing: float = 2.5) -> FormationSpec:
    """Everyone beside the leader on one line across its heading, left and right alternately.

    ``spacing`` [m] is the distance between neighbours on the line.
    """
    n = _robots(n_robots)
    s = real("spacing", spacing, POSITIVE, "m")
    return spec_from_offsets([(0.0, side * k * s) for k, side in _sides(n - 1)])


def column(n_robots: int = 5, spacing: float = 2.5) -> FormationSpec:
    """Everyone straight behind the leader, ``spacing`` [m] apart (a single file)."""
    n = _robots(n_robots)
    s = real("spacing", spacing, POSITIVE, "m")
    return spec_from_offsets([(-k * s, 0.0) for k in range(1, n)])


def diamond(n_robots: int = 5, spacing: float = 2.5) -> FormationSpec:
    """Diamond behind the leader (which is its front tip).

    ``n_robots = 4``: sides at ``(-s, +-s)``, tail at ``(-2 s, 0)``; ``5``: the same with a
    robot at the centre ``(-s, 0)``; ``7``: two diamonds nose to tail, sharing the vertex
    ``(-2 s, 0)`` (sides ``(-3 s, +-s)``, tail ``(-4 s, 0)``). ``s = spacing / sqrt(2)``, so
    ``spacing`` [m] is the length of a diamond's edge.
    """
    n = _robots(n_robots, allowed=(4, 5, 7))
    s = real("spacing", spacing, POSITIVE, "m") / math.sqrt(2.0)
    first = [(-s, s), (-s, -s), (-2 * s, 0.0)]
    offsets = {4: first, 5: [*first, (-s, 0.0)],
               7: [*first, (-3 * s, s), (-3 * s, -s), (-4 * s, 0.0)]}[n]
    return spec_from_offsets(offsets)


def make_shape(name: str, n_robots: int = 5, spacing: float = 2.5) -> FormationSpec:
    """A formation by name (one of :data:`SHAPES`), for notebooks' string parameters."""
    factories = {"wedge": wedge, "line_abreast": line_abreast, "column": column,
                 "diamond": diamond}
    if name not in factories:
        raise ValueError(f"shape must be one of {SHAPES}, got {name!r}")
    return factories[name](n_robots, spacing)


class RobotOfReference:
    """One robot of a multi-robot reference, as a single-robot reference.

    Lets any robot's reference (e.g. a follower of a
    :class:`~formation_lib.reference.formation.FormationReference`) lead a formation of its own.

    Parameters
    ----------
    reference
        Any reference (``n_robots``, ``names``, ``__call__``).
    robot : str or int
        The robot's name or index.
    """

    def __init__(self, reference, robot: str | int) -> None:
        names = tuple(reference.names)
        if isinstance(robot, str):
            if robot not in names:
                raise ValueError(f"robot {robot!r} is not in the reference; robots are {names}")
            index = names.index(robot)
        elif isinstance(robot, int | np.integer) and not isinstance(robot, bool) \
                and 0 <= robot < len(names):
            index = int(robot)
        else:
            raise ValueError(f"robot must be a name in {names} or an index in "
                             f"[0, {len(names) - 1}], got {robot!r}")
        self.reference = reference
        self.index = index
        self.n_robots = 1
        self.names = (names[index],)

    def select(self, state: ReferenceState) -> ReferenceState:
        """This robot's entries of a state of the whole reference."""
        k = slice(self.index, self.index + 1)
        return ReferenceState(**{f: np.asarray(getattr(state, f))[k] for f in _FIELDS})

    def __call__(self, t: float) -> ReferenceState:
        return self.select(self.reference(t))


class ChainReference:
    """A leader and followers of followers: a tree of separation-bearing formations.

    Robot 0 is the leader; every link attaches new followers to a robot already in the chain (the
    leader or a follower of an earlier link), through a
    :class:`~formation_lib.reference.formation.FormationReference` whose leader reference is that
    robot's reference. Followers are named ``F1, F2, ...`` across all links, in order.

    Parameters
    ----------
    leader_reference
        A single-robot reference.
    links : sequence of (parent, spec)
        ``parent``: the name of a robot already in the chain (``"leader"``, ``"F1"``, ...);
        ``spec``: a :class:`FormationSpec` or :class:`FormationChange` for its followers.
    reading, d, initial_heading
        As :class:`~formation_lib.reference.formation.FormationReference` (the same for every link).

    Attributes
    ----------
    parents : dict of str to str
        Each follower's direct leader.
    links : tuple of FormationReference
        One per link, in order.
    """

    def __init__(self, leader_reference, links: Sequence[tuple[str, FormationSpec |
                                                                FormationChange]],
                 *, reading: str = "offset", d: float | None = None,
                 initial_heading="steady") -> None:
        if getattr(leader_reference, "n_robots", None) != 1:
            raise ValueError("leader_reference must be a single-robot reference (n_robots == 1)")
        if not links:
            raise ValueError("links must hold at least one (parent, spec) pair")
        self.leader = leader_reference
        self.reading = reading
        self.parents: dict[str, str] = {}
        # grown link by link: a link's leader is evaluated through the links before it only,
        # so building (and integrating the heading of) link k never re-enters link k
        self._built: list[tuple[int, FormationReference]] = []
        names = ["leader"]
        for k, link in enumerate(links):
            try:
                parent, spec = link
            except (TypeError, ValueError):
                raise ValueError(f"links[{k}] must be a (parent name, spec) pair, got {link!r}"
                                 ) from None
            if parent not in names:
                raise ValueError(f"links[{k}]: parent {parent!r} is not (yet) in the chain; "
                                 f"robots so far are {tuple(names)}")
            index = names.index(parent)
            lead = (leader_reference if index == 0
                    else _ChainRobot(self, index, parent, n_links=len(self._built)))
            ref = FormationReference(lead, spec, reading=reading, d=d,
                                     initial_heading=initial_heading)
            new = [f"F{len(names) + j}" for j in range(ref.n_followers)]
            self.parents.update({name: parent for name in new})
            self._built.append((index, ref))
            names.extend(new)
        self.links = tuple(ref for _, ref in self._built)
        self.names = tuple(names)
        self.n_robots = len(names)

    def state(self, t: float, n_links: int | None = None) -> ReferenceState:
        """The reference at ``t`` [s] of the leader and the followers of the first ``n_links``."""
        built = self._built if n_links is None else self._built[:n_links]
        lead = self.leader(t)
        flat = {f: [np.asarray(getattr(lead, f), dtype=float)] for f in _FIELDS}
        for parent, ref in built:
            fields = {f: np.concatenate(flat[f]) for f in _FIELDS}
            fol = ref.followers(t, ReferenceState(**{f: v[parent:parent + 1]
                                                     for f, v in fields.items()}))
            for f in _FIELDS:
                flat[f].append(np.asarray(getattr(fol, f), dtype=float))
        return ReferenceState(**{f: np.concatenate(flat[f]) for f in _FIELDS})

    def __call__(self, t: float) -> ReferenceState:
        return self.state(t)

    def __repr__(self) -> str:
        return f"ChainReference(parents={self.parents}, reading={self.reading!r})"


class _ChainRobot:
    """Robot ``index`` of a chain, evaluated through its first ``n_links`` links only."""

    def __init__(self, chain: ChainReference, index: int, name: str, n_links: int) -> None:
        self._chain, self._index, self._n_links = chain, index, n_links
        self.n_robots = 1
        self.names = (name,)

    def __call__(self, t: float) -> ReferenceState:
        state = self._chain.state(t, self._n_links)
        k = slice(self._index, self._index + 1)
        return ReferenceState(**{f: np.asarray(getattr(state, f))[k] for f in _FIELDS})
