"""The committed figures do not depend on the CPU that wrote them (issue 17, item 3).

Part of the batch of ``make figures`` (``scripts/check_portability.py``: the single robot, the
formation and the PDC design notebooks) is executed again under another dispatch profile --
numpy without its widest SIMD paths (``NPY_DISABLE_CPU_FEATURES``), numba compiling for a
generic x86-64 (``NUMBA_CPU_NAME=generic``, in the profile's own numba cache), a fresh disk
cache -- and every file it writes must be byte-identical to the committed one in ``figures/``
(the source digest in the metrics files masked: it says which code wrote them). The same run
checks the batch's log: one line per run, no "Kernel is running over TCP" warning (IPC
kernels).

It fails when a committed figure or number carries digits that move with the machine (today's
main before issue 17: 16 of the 23 files these three runs write), and when the committed
``figures/`` are older than the code in a way that changes them (then ``make figures``).
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))

import check_portability  # noqa: E402

pytestmark = [pytest.mark.notebook, pytest.mark.slow]


def test_profile_disables_the_widest_simd_of_this_cpu():
    profile = check_portability.dispatch_profile()
    assert profile["NUMBA_CPU_NAME"] == "generic"
    from numpy._core import _multiarray_umath as mu

    disabled = profile["NPY_DISABLE_CPU_FEATURES"].split()
    have = [f for f in mu.__cpu_dispatch__ if mu.__cpu_features__.get(f)]
    assert set(disabled) <= set(have), "only features this CPU has (numpy refuses others)"
    if have:
        assert have[-1] in disabled, f"the widest present ({have[-1]}) is disabled: {disabled}"
    # the machine's OpenBLAS settings are left alone (some machines need them)
    assert not {"OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE"} & set(profile)


def test_batch_subset_writes_the_committed_bytes_under_another_dispatch_profile(tmp_path):
    # also the batch test of these runs (tests/test_notebooks.py runs the others with a short
    # t_final): every metric field, the claims and every named figure, here in full
    from _batch_checks import check_run_outputs
    from figures_batch import BATCH

    changed, seconds, log = check_portability.run(ROOT, keep=tmp_path)
    written = tmp_path / "checkout" / "figures"
    for run in (r for r in BATCH if r.name in check_portability.SUBSET):
        check_run_outputs(run, written)
    assert not changed, (
        f"under {check_portability.dispatch_profile()} these files differ from the committed "
        f"figures/ (machine-dependent digits, or figures/ older than the code: make figures):\n  "
        + "\n  ".join(changed))
    assert "TCP without encryption" not in log, "the batch's kernels run on IPC"
    runs = [line for line in log.splitlines() if re.match(r"\[\d+/\d+\] ", line)]
    assert len(runs) == len(check_portability.SUBSET), f"one line per run:\n{log}"
    print(f"portability subset: {len(runs)} runs in {seconds:.1f} s")


def test_ipc_kernels_in_one_folder_get_their_own_sockets_and_no_tcp_warning(tmp_path, capfd):
    import threading

    import nbformat
    import papermill as pm

    from formation_lib.runner import kernel_manager_class

    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell(
        "import json, os\nfrom ipykernel.kernelapp import IPKernelApp\n"
        "app = IPKernelApp.instance()\n"
        "print(json.dumps([app.transport, app.ip, os.getpid()]))")]
    nbformat.write(nb, tmp_path / "k.ipynb")
    errors = []

    def run(i):
        try:  # two kernels at once, same working folder: the case that collided
            pm.execute_notebook(str(tmp_path / "k.ipynb"), str(tmp_path / f"out{i}.ipynb"),
                                cwd=str(tmp_path), progress_bar=False, kernel_name="python3",
                                shutdown_kernel="immediate",
                                kernel_manager_class=kernel_manager_class())
        except Exception as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=300)
    assert not errors, errors
    seen = []
    for i in range(2):
        out = nbformat.read(tmp_path / f"out{i}.ipynb", as_version=4)
        seen.append(__import__("json").loads(out.cells[0].outputs[0]["text"]))
    assert [s[0] for s in seen] == ["ipc", "ipc"]
    assert seen[0][1] != seen[1][1], f"each kernel its own socket path: {seen}"
    assert "TCP without encryption" not in capfd.readouterr().err
    for _, ip, _ in seen:
        assert Path(ip).parent.name.startswith("formation_lib-ipc-")
        assert not Path(ip).parent.exists(), "a socket folder is removed with its kernel"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["k.ipynb", "out0.ipynb", "out1.ipynb"]
