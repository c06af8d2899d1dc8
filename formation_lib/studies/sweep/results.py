"""What a sweep returns: :class:`SweepResult` and, when chunks failed, :class:`SweepError`."""

from __future__ import annotations

from dataclasses import dataclass

from formation_lib.studies.sweep.grid import SweepGrid

__all__ = ["SweepResult", "SweepError"]


@dataclass(frozen=True, eq=False)
class SweepResult:
    """What a sweep returns.

    Attributes
    ----------
    table
        pandas DataFrame, one row per point of every successful chunk, in grid order:
        ``point`` (index in the grid), ``chunk``, the grid's columns (in their storage form:
        None as NaN, no limit as inf) and the measure's columns.
    failures : tuple of ChunkFailure
    grid : SweepGrid
    n_chunks : int
    computed, loaded : tuple of int
        Chunks computed by this call; chunks read back from the store.
    fingerprint : str
    """

    table: object
    failures: tuple
    grid: SweepGrid
    n_chunks: int
    computed: tuple
    loaded: tuple
    fingerprint: str

    @property
    def ok(self) -> bool:
        """Every chunk succeeded."""
        return not self.failures

    def failed_points(self):
        """pandas DataFrame of the failed points' grid columns with ``chunk``, ``error_type``
        and ``message``."""
        import pandas as pd

        frames = [f.parameters.assign(chunk=f.chunk, error_type=f.error_type, message=f.message)
                  for f in self.failures]
        if not frames:
            return self.grid.to_frame().iloc[:0].assign(chunk=0, error_type="", message="")
        return pd.concat(frames).sort_index()

    def raise_for_failures(self) -> SweepResult:
        """Raise :class:`SweepError` if a chunk failed; return ``self`` otherwise."""
        if self.failures:
            raise SweepError(self)
        return self


class SweepError(RuntimeError):
    """Chunks of a sweep failed; ``.result`` holds the others and ``.result.failures`` these."""

    def __init__(self, result: SweepResult) -> None:
        self.result = result
        lines = [f"{len(result.failures)} of {result.n_chunks} chunks failed (the other "
                 "chunks' results are in .result.table, and in the store if one was given):"]
        lines += [f"  {f}" for f in result.failures[:5]]
        if len(result.failures) > 5:
            lines.append(f"  ... and {len(result.failures) - 5} more (.result.failures)")
        super().__init__("\n".join(lines))
