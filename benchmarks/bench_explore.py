"""explore.ipynb's slider redraw: rebuilding the figure (the old ``interactive_output`` +
``plt.show()`` path) against updating the artists of one kept figure
(``formation_lib.studies.explorer_live``).

Both re-simulate the same starts (compiled engine, kernel warm) and end with PNG bytes, which
is what the browser receives. The ratio of the medians, measured side by side in one run, is
the number to read on this shared machine.

Run: ``make bench`` or ``.venv/bin/python benchmarks/bench_explore.py``.
"""

from __future__ import annotations

import io
import statistics
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import machine  # noqa: E402

STARTS = [(0.0, -0.5 - 0.05 * k, 0.1 * (k % 5), "kanayama", 2.0, 16.0, 8.0) for k in range(12)]


def rebuild(args) -> bytes:
    import matplotlib.pyplot as plt

    from formation_lib.studies import explorer as studies

    names = ("e_x", "e_y", "e_theta", "controller", "kx", "ky", "ktheta")
    result = studies.explore_run(**dict(zip(names, args, strict=True)), t_final=10.0)
    fig = studies.explore_figure(result, title="x")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    studies.explore_summary(result)
    return buf.getvalue()


def main() -> None:
    from formation_lib.studies.explorer_live import Explorer

    explorer = Explorer(t_final=10.0)

    def reuse(args) -> bytes:
        explorer.update(*args)
        return explorer.png()

    for fn in (rebuild, reuse):  # warm-up: compile or load the kernel, first layout
        fn(STARTS[0])
    times = {"rebuild the figure": [], "update the kept figure": []}
    sim = []
    for args in STARTS:  # interleaved, so load on the machine hits both alike
        t0 = time.perf_counter()
        rebuild(args)
        t1 = time.perf_counter()
        reuse(args)
        t2 = time.perf_counter()
        times["rebuild the figure"].append(t1 - t0)
        times["update the kept figure"].append(t2 - t1)
        sim.append(explorer.last.simulate_s)
    print(f"machine: {machine()}")
    print("| redraw (simulate + figure + PNG) | median [s] | max [s] |")
    print("|---|---:|---:|")
    for name, ts in times.items():
        print(f"| {name} | {statistics.median(ts):.3f} | {max(ts):.3f} |")
    print(f"| of which the simulation | {statistics.median(sim):.3f} | {max(sim):.3f} |")
    ratio = statistics.median(times["rebuild the figure"]) / statistics.median(
        times["update the kept figure"])
    print(f"\nkept figure vs rebuilt: {ratio:.1f}x faster ({len(STARTS)} redraws each)")


if __name__ == "__main__":
    main()
