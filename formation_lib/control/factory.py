"""Kinematic controllers by name, for the notebooks' string parameter ``controller``."""

from __future__ import annotations

import dataclasses

from formation_lib.control.adaptive import certified_design, reference_velocities
from formation_lib.control.conditions import Region
from formation_lib.control.kanayama import Kanayama, KanayamaGains
from formation_lib.control.kanayama_lmi import KanayamaLmiSpec
from formation_lib.control.literal import (
    LiteralSpec,
    design_literal,
)
from formation_lib.control.pdc import PdcSpec

__all__ = ["CONTROLLER_NAMES", "make_controller"]



CONTROLLER_NAMES = ("kanayama", "kanayama-lmi", "pdc", "paper-literal")

# --- factory ----------------------------------------------------------------------------------

_REGION_FIELDS = tuple(f.name for f in dataclasses.fields(Region))


def _split_region(kw: dict) -> dict:
    region_kw = {k: kw.pop(k) for k in list(kw) if k in _REGION_FIELDS}
    if region_kw:
        if "region" in kw:
            raise ValueError("give either region= or its fields (ex, ey, etheta, v_r, w_r)")
        kw["region"] = Region(**{k: tuple(v) if isinstance(v, list) else v
                                 for k, v in region_kw.items()})
    return kw


def _spec_from(cls, kw: dict):
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(kw) - names)
    if unknown:
        raise ValueError(f"unknown option(s) {unknown} for {cls.__name__}; accepted: "
                         f"{sorted(names | set(_REGION_FIELDS) - {'region'})}")
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in kw.items()})


_UNSET = object()


def _certified(cls, kw: dict, reference, t_final, initial_error):
    kw = _split_region(kw)
    velocities = None
    if reference is not None:
        if t_final is None:
            raise ValueError("t_final [s] is needed with reference=: the region must cover the "
                             "reference velocities of every robot over the whole run")
        velocities = reference_velocities(reference, t_final)
        if "region" in kw and not kw["region"].covers(velocities.v_r, velocities.w_r):
            raise ValueError(f"region {kw['region'].describe()} does not cover the reference "
                             f"velocities (v_r in {velocities.v_r} m/s, w_r in {velocities.w_r} "
                             f"rad/s over 0-{t_final} s); give a region that does, or none to "
                             f"have one chosen")
    # the request's own (19) point stays the spec's default; the starts are checked against it
    # and imposed as (19) when it does not certify them (None: no (19) at all)
    spec = _spec_from(cls, kw)
    starts = spec.initial_error if initial_error is _UNSET else initial_error
    if starts is None:
        spec = dataclasses.replace(spec, initial_error=None)
    design, status = certified_design(spec, starts, velocities)
    return design.controller(status)


def make_controller(name: str, *, reference=None, t_final: float | None = None,
                    initial_error=_UNSET, **kw):
    """A kinematic controller by name, for notebooks' string parameter ``controller``.

    Parameters
    ----------
    name : {"kanayama", "kanayama-lmi", "pdc", "paper-literal"}
        ``"kanayama"``: constant hand-tuned gains (``kw`` = :class:`KanayamaGains` fields);
        ``"kanayama-lmi"``: :func:`design_kanayama_lmi` (``kw`` = :class:`KanayamaLmiSpec`
        fields); ``"pdc"``: :func:`design_pdc` (``kw`` = :class:`PdcSpec` fields);
        ``"paper-literal"``: the uncertified literal reading with the diagonal-only gains
        (``kw`` = :class:`LiteralSpec` fields). For the LMI designs the region may be given
        by its fields directly (``ex``, ``ey``, ``etheta``, ``v_r``, ``w_r``).
    reference : reference, optional
        For the LMI designs: the reference the controller will track (every robot of it); the
        region is then chosen to cover every robot's reference velocities over ``[0, t_final]``
        (:mod:`formation_lib.control.adaptive`).
    t_final : float, optional
        Length of the run [s], required with ``reference``.
    initial_error : (3,) or (n, 3) or None, optional
        For the LMI designs: the robots' starts, checked against the certificate and imposed as
        LMI (19) when needed; default the spec's (the paper's ``(0, -0.5, 0)``); None: no (19).

    The default ``"pdc"`` design is read from its committed file, re-checked with numpy and
    without a solver call (:mod:`formation_lib.control.stored`); the LMI designs adapt
    (:func:`formation_lib.control.adaptive.certified_design`): the
    decay rate is the largest certifiable up to the requested ``alpha``, and starts that no
    design certifies give a design without (19) whose ``controller.certification`` says "not
    certified from this initial error". ``print(controller.certification)`` shows the status.

    Returns
    -------
    callable
        ``controller(t, error, ref) -> (v_d, w_d)``.

    Raises
    ------
    ValueError
        Unknown name (accepted names listed) or option; a reference speed ``v_r <= 0``.
    LmiError
        No design exists at all for the request (the reason in the message).
    """
    kw = dict(kw)
    if name in ("kanayama-lmi", "pdc"):
        cls = KanayamaLmiSpec if name == "kanayama-lmi" else PdcSpec
        return _certified(cls, kw, reference, t_final, initial_error)
    if reference is not None or t_final is not None or initial_error is not _UNSET:
        raise ValueError(f"reference, t_final and initial_error apply to the LMI designs "
                         f"('pdc', 'kanayama-lmi'), not to {name!r}")
    if name == "kanayama":
        return Kanayama(_spec_from(KanayamaGains, kw))
    if name == "paper-literal":
        return design_literal(_spec_from(LiteralSpec, kw)).controller()
    raise ValueError(f"unknown controller {name!r}; accepted names: {', '.join(CONTROLLER_NAMES)}")

