"""`make designs`: solve the default certified designs once and store them as data.

Solves the default T-S PDC design (``design_pdc(PdcSpec())``, cvxpy with CLARABEL), rounds
``P`` and the rule gains to :data:`formation_lib.control.stored.SIGNIFICANT_DIGITS`
significant digits, re-checks every LMI block on the rounded values with numpy, and writes
``formation_lib/control/designs/pdc_default.json`` (:mod:`formation_lib.control.stored`). Every
default run then reads the design from that file instead of solving it, so a solver or BLAS
difference between machines cannot reach a committed figure (issue 17, item 1).

Run it after a change to the LMIs, the default spec or the solver; commit the file, then
``make figures`` and ``make notebooks``. The disk cache is bypassed: the design is solved here.

A committed file that loads (every block re-checked), holds the same spec and agrees with this
machine's fresh solve within :data:`formation_lib.control.stored.AGREEMENT_BOUND` is kept as it
is (another machine's solve differs from it by BLAS round-off only): so ``make designs`` on a
fresh clone changes nothing unless the design itself changed. ``--force`` rewrites regardless.

Usage: ``python scripts/make_designs.py [--check | --force]`` (``--check``: solve and compare
with the committed file, write nothing; exit status 1 when they disagree beyond the bound).
"""

from __future__ import annotations

import argparse
import os
import sys

os.environ.pop("FORMATION_LIB_CACHE_DIR", None)  # solve here, never read a cached solve

from formation_lib.control.pdc import PdcSpec, design_pdc  # noqa: E402
from formation_lib.control.stored import (  # noqa: E402
    DESIGNS_DIR,
    StoredDesignError,
    agreement,
    load_design,
    write_design,
)

TARGETS = {"pdc_default.json": PdcSpec()}
"""File name -> spec of every stored design (the defaults every default run uses)."""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--check", action="store_true",
                      help="compare a fresh solve with the committed files; write nothing")
    mode.add_argument("--force", action="store_true",
                      help="rewrite the files even when they agree with the fresh solve")
    args = parser.parse_args(argv)
    status = 0
    for name, spec in TARGETS.items():
        path = DESIGNS_DIR / name
        fresh = design_pdc.__wrapped__(spec)  # uncached: a solve of this session
        try:
            committed = load_design(path)
            result = agreement(committed, fresh) if committed.spec == spec else None
        except (OSError, StoredDesignError) as exc:
            if args.check:
                raise
            print(f"{name}: rewriting ({exc})")
            result = None
        if args.check:
            print(f"{name}:\n{result}")
            status |= 0 if result is not None and result.agree else 1
            continue
        if result is not None and result.agree and not args.force:
            print(f"{name}: kept (it loads, has this spec and agrees with this machine's "
                  f"solve; --force rewrites it)")
            continue
        payload = write_design(fresh, path)
        r = payload["rounding"]
        print(f"wrote {path.relative_to(DESIGNS_DIR.parents[2])}: {fresh.rules.n_rules} rules, "
              f"alpha = {fresh.alpha:g} 1/s, {sum(payload['lmi']['blocks'].values())} blocks "
              f"re-checked on values rounded to {r['significant_digits']} digits (smallest "
              f"margin {r['smallest_margin_rounded']:g}, rounding moved a block by at most "
              f"{r['largest_block_change_2norm']:g}; imposed margin {r['imposed_margin']:g})")
    return status


if __name__ == "__main__":
    sys.exit(main())
