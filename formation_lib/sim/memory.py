"""The memory a ``record`` choice asks for, estimated before anything is allocated.

A trace keeps, per recorded sample, 8 bytes of time and, per robot, the float64 columns of
every stored signal (the derived velocity errors are differences computed at the end, stored
once more) and one byte of the limiter flag. ``record="metrics"`` keeps a few numbers per robot
whatever the run's length. :func:`check_memory` refuses, naming ``t_final``, ``record``,
``record_every``, the estimate and the limit it used, a trace larger than the tightest of

- the memory available on the machine now (``psutil.virtual_memory().available``, else
  ``MemAvailable`` of ``/proc/meminfo``),
- what the process's cgroup still allows (``memory.max - memory.current`` of cgroup v2, or
  ``memory.limit_in_bytes - memory.usage_in_bytes`` of v1, the tightest over its ancestors),
  as a container or a batch scheduler sets it,
- what ``RLIMIT_AS`` (``ulimit -v``) leaves of the address space (the limit minus VmSize),

no check when none can be read. Without the last two a run under ``ulimit -v 4G`` on a machine
with 20 GiB free passed the check and died with numpy's bare ``MemoryError``.
"""

from __future__ import annotations

import math
from pathlib import Path

__all__ = ["WIDTHS", "DERIVED", "stored_fields", "record_bytes", "available_bytes",
           "memory_limit", "check_memory"]

CGROUP_ROOT = "/sys/fs/cgroup"
"""Where the cgroup hierarchies are mounted (a module attribute so tests can point elsewhere)."""
PROC_SELF_CGROUP = "/proc/self/cgroup"
"""This process's cgroup membership (``hierarchy:controllers:path`` lines)."""

WIDTHS = {"pose": 3, "reference_pose": 3, "reference_velocity": 2, "posture_error": 3,
          "command": 2, "kinematic_velocity_error": 2, "wheel_reference": 2, "wheel_speed": 2,
          "dynamic_velocity_error": 2, "torque": 2, "saturated": 1}
"""Columns per robot of each signal of a trace (``saturated`` is one byte, the others 8)."""

DERIVED = {"kinematic_velocity_error": ("reference_velocity", "command"),
           "dynamic_velocity_error": ("wheel_reference", "wheel_speed")}
"""Signals computed at the end as differences of two stored ones."""


def stored_fields(wanted) -> tuple[set, set]:
    """(signals recorded step by step, derived signals computed at the end) for ``wanted``."""
    wanted = set(wanted)
    derived = wanted & set(DERIVED)
    stored = wanted - derived
    for f in derived:
        stored.update(DERIVED[f])
    return stored, derived


def record_bytes(n_rec: int, n_robots: int, wanted) -> int:
    """Bytes of the trace of ``n_rec`` samples of ``n_robots`` (``wanted``: signal names, or
    ``"metrics"`` for no trace)."""
    if wanted == "metrics":
        return 0
    stored, derived = stored_fields(wanted)
    per = sum(1 if f == "saturated" else 8 * WIDTHS[f] for f in stored | derived)
    return int(n_rec) * (8 + int(n_robots) * per)


def _size(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"):
        if n < 1024 or unit == "EiB":
            return f"{n:.3g} {unit}"
        n /= 1024
    return f"{n:.3g} EiB"


def _read_int(path: Path) -> int | None:
    """The integer in a one-line kernel file, or None (absent, unreadable, ``max``)."""
    try:
        text = path.read_text().split()[0]
    except (OSError, IndexError):
        return None
    return int(text) if text.isdigit() else None


# A cgroup v1 memory controller with no limit reports a page-rounded 2**63 - 1; anything this
# large is "no limit" (no machine has 2**60 bytes, 1 EiB).
_UNLIMITED = 2**60


def _cgroup_dirs() -> list[Path]:
    """The memory cgroup folders of this process, innermost first (v2 then v1 layout)."""
    try:
        lines = Path(PROC_SELF_CGROUP).read_text().splitlines()
    except OSError:
        return []
    root, dirs = Path(CGROUP_ROOT), []
    for line in lines:
        _, controllers, path = (line.split(":", 2) + ["", ""])[:3]
        if controllers == "":  # v2 unified hierarchy: 0::/path
            base = root
        elif "memory" in controllers.split(","):
            base = root / "memory"
        else:
            continue
        node = base / path.lstrip("/")
        # a limit set on a parent cgroup holds for its children too
        while True:
            dirs.append(node)
            if node == base or base not in node.parents:
                break
            node = node.parent
    return dirs


def cgroup_headroom() -> tuple[int, str] | None:
    """(bytes the cgroup still allows, where the limit was read) for the tightest memory limit
    of this process's cgroups (``memory.max`` of cgroup v2, ``memory.limit_in_bytes`` of v1),
    or None when none is set."""
    best = None
    for node in _cgroup_dirs():
        for limit_file, usage_file in (("memory.max", "memory.current"),
                                       ("memory.limit_in_bytes", "memory.usage_in_bytes")):
            limit = _read_int(node / limit_file)
            if limit is None or limit >= _UNLIMITED:
                continue
            used = _read_int(node / usage_file) or 0
            room = max(limit - used, 0)
            if best is None or room < best[0]:
                best = (room, f"the cgroup limit {limit_file} = {_size(limit)} of "
                              f"{node} ({_size(used)} in use)")
    return best


def address_space_headroom() -> tuple[int, str] | None:
    """(bytes of address space this process may still map, a description) under ``RLIMIT_AS``
    (``ulimit -v``), or None when it is unlimited or cannot be read."""
    try:
        import resource
    except ImportError:  # not on Windows
        return None
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft == resource.RLIM_INFINITY or soft < 0:
        return None
    used = _mapped_bytes()
    return max(soft - used, 0), (f"the address-space limit RLIMIT_AS (ulimit -v) = "
                                 f"{_size(soft)} ({_size(used)} mapped)")


def _mapped_bytes() -> int:
    """The address space this process has mapped now (VmSize) [bytes], 0 when unknown."""
    try:
        import psutil

        return int(psutil.Process().memory_info().vms)
    except (ImportError, OSError):
        pass
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def system_available() -> tuple[int, str] | None:
    """(memory available on the machine now, a description), or None when it cannot be read."""
    try:
        import psutil

        return int(psutil.virtual_memory().available), "the memory available on this machine"
    except ImportError:
        pass
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return (int(line.split()[1]) * 1024,
                            "the memory available on this machine (MemAvailable)")
    except OSError:
        pass
    return None


def memory_limit() -> tuple[int, str] | None:
    """The tightest of the machine's available memory, the cgroup's ``memory.max`` and
    ``RLIMIT_AS``: (bytes a new allocation may take, which limit that is), or None."""
    found = [x for x in (system_available(), cgroup_headroom(), address_space_headroom())
             if x is not None]
    return min(found, key=lambda x: x[0]) if found else None


def available_bytes() -> int | None:
    """Memory available to a new allocation now [bytes] (see :func:`memory_limit`), or None
    when nothing can be read."""
    limit = memory_limit()
    return None if limit is None else limit[0]


def check_memory(*, t_final: float, dt: float, n_steps: int, record, record_every: int,
                 n_robots: int, wanted, available: int | None = None) -> int:
    """The estimate [bytes]; ``ValueError`` naming the limit it used when it exceeds it
    (``available``: a byte count to compare against instead of :func:`memory_limit`)."""
    n_rec = n_steps // record_every + 1
    need = record_bytes(n_rec, n_robots, wanted)
    if need == 0:
        return need
    limit = memory_limit() if available is None else (available, "the memory given")
    if limit is None or need <= limit[0]:
        return need
    have, which = limit
    every = math.ceil(record_every * need / max(have, 1))
    raise ValueError(
        f"record={record!r} with t_final = {t_final:g} s, dt = {dt:g} s and record_every = "
        f"{record_every} keeps {n_rec:.4g} samples of {n_robots} robot(s): about {_size(need)}, "
        f"more than the {_size(have)} available under {which}; use record_every >= {every}, "
        f"fewer signals (record=('pose', ...)), or record='metrics' (constant memory)")
