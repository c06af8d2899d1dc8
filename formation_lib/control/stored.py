"""Certified designs stored as data: the default PDC design is read from a file, not re-solved.

An LMI solution is one point of a feasible set, chosen by the solver's iterates, and those move
with the rounding of the BLAS kernel the CPU selects (issue 17: the default design's ``P[0, 0]``
is 2.3617331 with one OpenBLAS kernel and 2.3617184 with another). Everything downstream of the
gains follows, so a design solved on every run makes every committed figure machine-dependent.
The default designs are therefore solved once, by ``make designs`` (``scripts/make_designs.py``),
and committed as small JSON files in ``formation_lib/control/designs/``: the Lyapunov matrix
``P``, the rule gains ``F_m``, the decay rate, the region and the whole LMI spec, the LMI
families and block counts, and the solver and package versions that produced them.

**Rounded, then certified.** ``P`` and ``F`` are stored rounded to :data:`SIGNIFICANT_DIGITS`
significant digits, and the certificate is about the rounded values: they are what every run
uses. Rounding an entry ``x`` to 7 significant digits moves it by at most ``5e-7 |x|``; a block
``G`` (affine in ``X = P^-1`` and bilinear in ``(F_m, X)``) then moves by a few times that in
norm, which by Weyl's inequality bounds the move of its extreme eigenvalue: about 1e-6 for the
default design, under the 1e-5 strictness margin every block is solved with. ``make designs``
re-checks the rounded values and refuses to write a file whose smallest margin fell below half
the imposed margin; the perturbation and the margins it measured are written into the file.

**Verified on loading.** :func:`load_design` re-runs the numpy re-check of every LMI block
(:func:`formation_lib.control.lmi.recheck_blocks`, the same builder the solver is given, with
``X = P^-1`` and ``M_m = F_m X``), and refuses a file whose block fails with
:class:`StoredDesignError` naming the file and the block; a file written for other LMI families
or block counts than the code now poses is refused too ("run make designs"). No cvxpy import:
a default run never calls the solver.

**Used only where it applies.** :func:`stored_design` returns the stored design for a spec equal
(field by field, exactly) to the stored one, else None; :mod:`formation_lib.control.adaptive`
then designs on the fly exactly as before (another region, rate, bound or robot).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.metadata
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from formation_lib.control.conditions import Region, _freeze, input_bound
from formation_lib.control.lmi import (
    BlockMargin,
    CertificateError,
    bmat,
    recheck_blocks,
    require_right_signs,
)
from formation_lib.control.pdc import PdcDesign, PdcSpec, _pdc_builder, pdc_rules
from formation_lib.robot.params import RobotParams

__all__ = ["DESIGNS_DIR", "SIGNIFICANT_DIGITS", "FORMAT", "StoredDesignError", "load_design",
           "stored_designs", "stored_design", "design_payload", "write_design",
           "round_significant", "DesignAgreement", "agreement", "stored_and_fresh"]

DESIGNS_DIR = Path(__file__).resolve().parent / "designs"
"""Folder of the committed designs (``*.json``, package data)."""

FORMAT = "formation_lib stored LMI design, format 1"

SIGNIFICANT_DIGITS = 7
"""Significant digits of the stored ``P`` and ``F`` (module docstring: why this is safe)."""

PACKAGES = ("cvxpy", "clarabel", "scs", "numpy", "scipy")
"""Packages whose versions are recorded with a design."""


class StoredDesignError(CertificateError):
    """A stored design file is malformed, stale or fails the numpy re-check of a block."""


def round_significant(values, digits: int = SIGNIFICANT_DIGITS) -> np.ndarray:
    """``values`` rounded to ``digits`` significant digits (decimal, through ``%e``: exact and
    the same on every machine)."""
    arr = np.asarray(values, dtype=float)
    out = np.array([float(f"{v:.{digits - 1}e}") for v in arr.reshape(-1)])
    return out.reshape(arr.shape)


# --- the spec as data -----------------------------------------------------------------------------


def _plain(value):
    if dataclasses.is_dataclass(value):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    return value


def _tuples(value):
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def _spec_from(data: dict, where: str) -> PdcSpec:
    try:
        kw = {k: _tuples(v) for k, v in data.items()}
        kw["region"] = Region(**{k: _tuples(v) for k, v in data["region"].items()})
        kw["robot"] = RobotParams(**data["robot"])
        return PdcSpec(**kw)
    except (KeyError, TypeError, ValueError) as exc:
        raise StoredDesignError(f"stored design {where}: its 'spec' is not a PdcSpec ({exc}); "
                                f"run `make designs`") from None


# --- loading and verifying ------------------------------------------------------------------------


def _families(margins) -> dict[str, int]:
    out: dict[str, int] = {}
    for bm in margins:
        out[bm.block.family] = out.get(bm.block.family, 0) + 1
    return out


def _array(data: dict, key: str, shape: tuple[int, ...], where: str) -> np.ndarray:
    try:
        arr = np.array(data[key], dtype=float)
    except (KeyError, TypeError, ValueError):
        raise StoredDesignError(f"stored design {where}: {key!r} missing or not numbers") from None
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        raise StoredDesignError(f"stored design {where}: {key!r} must be {shape} finite "
                                f"numbers, got shape {arr.shape}")
    return arr


def load_design(path: str | Path) -> PdcDesign:
    """Read a stored PDC design and re-check every LMI block of it with numpy.

    Parameters
    ----------
    path : str or Path
        A file written by :func:`write_design` (``make designs``).

    Returns
    -------
    PdcDesign
        ``P`` and ``F`` as stored, ``X = P^-1``, ``margins`` recomputed here, ``source`` the
        file's name; ``status``, ``solver`` and ``solver_version`` those of the solve that wrote
        it, ``solve_time`` 0.

    Raises
    ------
    StoredDesignError
        The file is not a stored design, was written for other LMI families or block counts
        than the code now poses, or a recomputed block has the wrong sign (the block named).
    """
    path = Path(path)
    where = path.name
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise StoredDesignError(f"stored design {path}: not readable as JSON ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT or data.get("design") != "pdc":
        raise StoredDesignError(f"stored design {where}: not a '{FORMAT}' file of design 'pdc'")
    spec = _spec_from(data.get("spec", {}), where)
    rules = pdc_rules(spec.region)
    mu = input_bound(spec.region, spec.robot, spec.wheel_limit, spec.mu)
    P = _array(data, "P", (3, 3), where)
    F = _array(data, "F", (rules.n_rules, 2, 3), where)
    if not np.array_equal(P, P.T):
        raise StoredDesignError(f"stored design {where}: P is not symmetric")
    alpha = data.get("alpha")
    if not isinstance(alpha, int | float) or not math.isfinite(alpha) or alpha < 0 \
            or alpha != spec.alpha:
        raise StoredDesignError(f"stored design {where}: alpha must equal the spec's decay rate "
                                f"{spec.alpha} 1/s, got {alpha!r}")
    X = np.linalg.inv(P)
    X = (X + X.T) / 2
    margins = recheck_blocks(_pdc_builder(spec, rules, mu), X, F, alpha)
    stored_families = data.get("lmi", {}).get("blocks")
    if stored_families != _families(margins):
        raise StoredDesignError(
            f"stored design {where} was written for the LMI blocks {stored_families}; the code "
            f"now poses {_families(margins)}: run `make designs`")
    require_right_signs(margins, f"in stored design {where} (rounded values, X = P^-1); "
                                 f"run `make designs`", error=StoredDesignError)
    solver = data.get("solver", {})
    _freeze(X, P, F)
    return PdcDesign(spec=spec, rules=rules, X=X, P=P, F=F, alpha=float(alpha), mu=mu,
                     solver=str(solver.get("name", "unknown")),
                     solver_version=str(solver.get("version", "unknown")),
                     status=str(solver.get("status", "unknown")), solve_time=0.0,
                     margins=margins, source=f"stored: formation_lib/control/designs/{where}")


@functools.lru_cache(maxsize=1)
def stored_designs() -> dict[PdcSpec, PdcDesign]:
    """Every committed design of :data:`DESIGNS_DIR`, verified (:func:`load_design`), by spec.

    Raises
    ------
    StoredDesignError
        A committed file fails verification (a stale design is never used silently).
    """
    return {d.spec: d for d in map(load_design, sorted(DESIGNS_DIR.glob("*.json")))}


def stored_design(spec) -> PdcDesign | None:
    """The stored design whose spec equals ``spec`` (every field, exactly), else None."""
    return stored_designs().get(spec) if isinstance(spec, PdcSpec) else None


# --- writing (make designs) -----------------------------------------------------------------------


def _version(name: str) -> str:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def _two_digits(x: float) -> float:
    return float(f"{x:.1e}")


def _block_perturbation(spec: PdcSpec, design: PdcDesign, X: np.ndarray, F: np.ndarray
                        ) -> float:
    """Largest ``||G(rounded) - G(solved)||_2`` over the blocks (Weyl: it bounds how far any
    block's extreme eigenvalue moved)."""
    build = _pdc_builder(spec, design.rules, design.mu)

    def blocks(X_, F_):
        X_ = (X_ + X_.T) / 2
        return [g for _, g in build(X_, [f @ X_ for f in F_], design.alpha, bmat)]

    return max(float(np.linalg.norm(a - b, 2))
               for a, b in zip(blocks(X, F), blocks(design.X, design.F), strict=True))


def design_payload(design: PdcDesign, digits: int = SIGNIFICANT_DIGITS) -> dict:
    """The file content for a freshly solved ``design``: ``P``, ``F`` rounded, re-checked.

    Raises
    ------
    StoredDesignError
        The rounded values fail a block, or keep less than half the imposed margin.
    """
    if design.source != "solved":
        raise ValueError(f"design must be a fresh solve (design_pdc), got one {design.source}")
    spec = design.spec
    P = round_significant(design.P, digits)
    P = (P + P.T) / 2  # rounding is symmetric already; this only guards against a bad input
    F = round_significant(design.F, digits)
    X = np.linalg.inv(P)
    X = (X + X.T) / 2
    margins = recheck_blocks(_pdc_builder(spec, design.rules, design.mu), X, F, design.alpha)
    require_right_signs(margins, f"after rounding to {digits} significant digits",
                        error=StoredDesignError)
    weakest = min(margins, key=lambda bm: bm.margin)
    if weakest.margin < 0.5 * spec.margin:
        raise StoredDesignError(
            f"after rounding to {digits} significant digits the block "
            f"{weakest.block.describe()} keeps margin {weakest.margin:.3g} < half the imposed "
            f"{spec.margin:g}: store more digits")
    solved = min(bm.margin for bm in design.margins)
    return {
        "format": FORMAT,
        "design": "pdc",
        "written_by": "make designs (scripts/make_designs.py): solved with cvxpy, rounded, "
                      "re-checked with numpy",
        "spec": _plain(spec),
        "alpha": spec.alpha,
        "mu_m_per_s": _plain(design.mu),
        "rules": list(design.rules.labels()),
        "lmi": {
            "families": "Tanaka-Wang (2001): stability (18) per rule and rule pair with decay "
                        "rate alpha, initial condition (19), input bound (20) per rule and "
                        "wheel, output bound (21) per error; X = P^-1, M_m = F_m X",
            "objective": f"maximise log det X - {spec.gain_penalty:g} sum_m ||M_m||_F",
            "blocks": _families(margins),
        },
        "rounding": {
            "significant_digits": digits,
            "largest_block_change_2norm": _two_digits(_block_perturbation(spec, design, X, F)),
            "smallest_margin_solved": _two_digits(solved),
            "smallest_margin_rounded": _two_digits(weakest.margin),
            "imposed_margin": spec.margin,
        },
        "solver": {"name": design.solver, "version": design.solver_version,
                   "status": design.status},
        "packages": {"python": sys.version.split()[0],
                     **{name: _version(name) for name in PACKAGES}},
        "P": P.tolist(),
        "F": F.tolist(),
    }


def _dumps(value, indent: int = 0) -> str:
    """JSON with every innermost list of numbers on one line (``P`` row by row)."""
    pad = "  " * (indent + 1)
    if isinstance(value, dict):
        items = [f"{pad}{json.dumps(k)}: {_dumps(v, indent + 1)}" for k, v in value.items()]
        return "{\n" + ",\n".join(items) + "\n" + "  " * indent + "}" if items else "{}"
    if isinstance(value, list) and value and all(isinstance(v, list) for v in value):
        return "[\n" + ",\n".join(pad + _dumps(v, indent + 1) for v in value) + "\n" \
            + "  " * indent + "]"
    return json.dumps(value)


def write_design(design: PdcDesign, path: str | Path, digits: int = SIGNIFICANT_DIGITS) -> dict:
    """Write :func:`design_payload` to ``path`` and check that :func:`load_design` accepts it."""
    payload = design_payload(design, digits)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(_dumps(payload) + "\n")
    load_design(path)
    return payload


# --- the stored design beside a fresh solve (notebooks/pdc_design.ipynb) --------------------------


AGREEMENT_BOUND = 1e-3
"""Bound on the stored-vs-fresh difference [relative to the largest entry]: solves on different
BLAS kernels differ by 6.0e-6 in ``P`` and 1.5e-5 in ``F`` (measured: the default OpenBLAS
kernel against ``OPENBLAS_CORETYPE=Sandybridge``), rounding adds 5e-7; 1e-3 leaves a factor of
about 70 for other machines, so that the printed verdict is the same on every one, and still
says that the gains agree to three digits."""


@dataclass(frozen=True)
class DesignAgreement:
    """How a stored design and a fresh solve of the same spec compare (printable).

    Attributes
    ----------
    P_difference, F_difference : float
        ``max |stored - fresh|`` over the entries, relative to the largest entry of the fresh.
    alpha_equal : bool
        Whether both certify the same decay rate.
    fresh_margins : tuple of BlockMargin
        The fresh solve's re-checked blocks.
    bound : float
        :data:`AGREEMENT_BOUND`.
    source : str
        Where the stored design comes from.
    """

    P_difference: float
    F_difference: float
    alpha_equal: bool
    fresh_margins: tuple[BlockMargin, ...]
    bound: float = AGREEMENT_BOUND
    source: str = ""

    @property
    def agree(self) -> bool:
        return self.alpha_equal and max(self.P_difference, self.F_difference) < self.bound

    def __str__(self) -> str:
        # the differences themselves depend on the machine's BLAS kernel: printed as a bound
        def within(x):
            return f"< {self.bound:.0e}" if x < self.bound else f">= {self.bound:.0e} (DIFFERS)"
        fresh_ok = all(bm.margin > 0 for bm in self.fresh_margins)
        return "\n".join([
            "the stored design beside a fresh solve of the same spec on this machine:",
            f"  P: max |stored - fresh| / max |fresh| {within(self.P_difference)}",
            f"  F: max |stored - fresh| / max |fresh| {within(self.F_difference)}",
            f"  decay rate: {'the same' if self.alpha_equal else 'DIFFERENT'}; fresh solve's "
            f"blocks all of the right sign: {fresh_ok}",
            f"  verdict: {'agree' if self.agree else 'DO NOT AGREE: run make designs'} "
            f"(bound {self.bound:.0e}: solver and BLAS round-off, not a design difference)",
        ])


def agreement(stored: PdcDesign, fresh: PdcDesign) -> DesignAgreement:
    """Compare a stored design with a fresh solve (``design_pdc(stored.spec)``)."""
    def rel(a, b):
        return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(b)))
    return DesignAgreement(P_difference=rel(stored.P, fresh.P),
                           F_difference=rel(stored.F, fresh.F),
                           alpha_equal=stored.alpha == fresh.alpha,
                           fresh_margins=fresh.margins, source=stored.source)


def stored_and_fresh(design) -> str:
    """The stored design (file, rounding, solver and versions, ``P``) beside a fresh solve of its
    spec on this machine (``design_pdc``, cvxpy imported here), their agreement as a bound.

    For a design that was not read from a file (another spec, or Kanayama-LMI), one line saying
    so: it was solved in this session.
    """
    if not isinstance(design, PdcDesign) or not design.source.startswith("stored"):
        return (f"design solved in this session ({getattr(design, 'design_name', '?')}): no "
                f"stored design has this spec (stored: the default PdcSpec(), `make designs`)")
    from formation_lib.control.pdc import design_pdc

    name = design.source.rpartition("/")[2]
    meta = json.loads((DESIGNS_DIR / name).read_text())
    r, packages = meta["rounding"], meta["packages"]
    rows = "\n".join("    [" + ", ".join(f"{v:.{r['significant_digits']}g}" for v in row) + "]"
                     for row in design.P)
    fresh = design_pdc(design.spec)
    return "\n".join([
        f"stored design: formation_lib/control/designs/{name} (written by `make designs`)",
        f"  solved with {design.solver} {design.solver_version} (status {design.status}) "
        f"through cvxpy {packages['cvxpy']}, numpy {packages['numpy']}",
        f"  P and F stored to {r['significant_digits']} significant digits, every LMI block "
        f"re-checked on the rounded values when loaded: rounding moved a block by at most "
        f"{r['largest_block_change_2norm']:.1e}, the smallest margin is "
        f"{r['smallest_margin_rounded']:.1e} (imposed {r['imposed_margin']:g})",
        "  P (stored) =",
        rows,
        str(agreement(design, fresh)),
    ])
