"""Bytes of the compiled kernels' results over a case matrix, for before/after comparisons.

A refactor of :mod:`formation_lib.sim._kernel` / ``_vkernel`` / the equation modules must keep
every result bit-identical: this writes a digest per case (and the raw arrays) so that two
checkouts can be compared, ``--compare A.npz B.npz`` prints the cases that differ and by how
much. Cases: both kernels x Kanayama / PDC / paper-literal x five references (the curve
itself, one per robot or "shared" by the batch; the follower readings offset, rigid, direct)
x dynamics on/off x record "all" / "metrics";
plus the scalar kernel's sampled-data and noisy cases and a user law (``custom_law``) on both
kernels. 0.3 s runs of 20 robots (the vectorised kernel forced).

Run: ``.venv/bin/python benchmarks/snapshot_kernels.py OUT.npz``;
``.venv/bin/python benchmarks/snapshot_kernels.py --compare A.npz B.npz``.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

T_FINAL, N = 0.3, 20


def _law(t, e_x, e_y, e_theta, v_r, w_r, params):  # Kanayama, as a user would write it
    return (v_r * math.cos(e_theta) + params[0] * e_x,
            w_r + v_r * (params[1] * e_y + params[2] * math.sin(e_theta)))


def _cases():
    import formation_lib as fl
    from formation_lib.control.factory import make_controller
    from formation_lib.reference.curves import circle
    from formation_lib.reference.formation import FormationReference

    laws = {"kanayama": lambda: fl.Kanayama(np.array((2.0, 16.0, 8.0))),
            "pdc": lambda: make_controller("pdc"),
            "literal": lambda: make_controller("paper-literal")}
    err = np.column_stack((np.linspace(-0.3, 0.3, N), np.linspace(0.2, -0.2, N),
                           np.linspace(-0.4, 0.4, N)))

    def ref(reading):
        if reading is None:
            return circle(radius=np.linspace(1.5, 2.5, N))
        if reading == "shared":  # one curve for the whole batch (the vector kernel's shortcut)
            return circle(radius=np.full(N, 2.0))
        return FormationReference(circle(), reading=reading)

    for kernel in ("scalar", "vector"):
        for law in laws:
            for reading in (None, "shared", "offset", "rigid", "direct"):
                for dyn in (True, False):
                    for record in ("all", "metrics"):
                        r = ref(reading)
                        e = err if reading in (None, "shared") else err[: r.n_robots]
                        yield (f"{kernel}-{law}-{reading}-{'dyn' if dyn else 'kin'}-{record}",
                               kernel, r, laws[law](),
                               dict(dynamics=dyn, record=record, initial_error=e,
                                    wheel_limit=30.0))
        user = fl.custom_law(_law, (2.0, 16.0, 8.0))
        for record in ("all", "metrics"):
            yield (f"{kernel}-user-None-dyn-{record}", kernel, ref(None), user,
                   dict(record=record, initial_error=err, wheel_limit=30.0))
    for law in laws:
        for opts in (dict(control_period=5e-3), dict(wheel_speed_noise=0.1, seed=3),
                     dict(control_period=5e-3, wheel_speed_noise=0.1, seed=3)):
            tag = "-".join(sorted(opts))
            yield (f"sampled-{law}-{tag}", "scalar", ref(None), laws[law](),
                   dict(initial_error=err, wheel_limit=30.0, **opts))


def _arrays(res) -> dict[str, np.ndarray]:
    out = {}
    for name in ("pose", "reference_pose", "reference_velocity", "posture_error", "command",
                 "wheel_reference", "wheel_speed", "torque", "saturated"):
        value = getattr(res, name, None)
        if value is not None:
            out[name] = np.asarray(value)
    if not out:  # SimulationMetrics
        out = {f"metric:{key}": np.asarray(value) for key, value in res.values.items()}
        out["final_pose"] = np.asarray(res.final_pose)
    return out


def snapshot(path: str) -> None:
    from formation_lib.sim import engine
    from formation_lib.sim.simulate import simulate

    data = {}
    for name, kernel, ref, law, opts in _cases():
        engine.KERNEL = kernel
        res = simulate(ref, law, t_final=T_FINAL, dt=1e-3, engine="numba", **opts)
        for key, value in _arrays(res).items():
            data[f"{name}/{key}"] = value
    engine.KERNEL = None
    np.savez(path, **data)
    print(f"{len(data)} arrays -> {path}")


def compare(a_path: str, b_path: str) -> int:
    a, b = np.load(a_path), np.load(b_path)
    keys = sorted(set(a.files) | set(b.files))
    bad = 0
    for key in keys:
        if key not in a.files or key not in b.files:
            print(f"missing in one: {key}")
            bad += 1
            continue
        x, y = a[key], b[key]
        if x.shape != y.shape or x.tobytes() != y.tobytes():
            diff = (np.nanmax(np.abs(x.astype(float) - y.astype(float)))
                    if x.shape == y.shape else "shape")
            print(f"differs: {key} max |diff| {diff}")
            bad += 1
    print(f"{len(keys)} arrays, {bad} differ")
    return bad


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("out", nargs="?")
    ap.add_argument("--compare", nargs=2)
    args = ap.parse_args()
    if args.compare:
        raise SystemExit(1 if compare(*args.compare) else 0)
    snapshot(args.out)
