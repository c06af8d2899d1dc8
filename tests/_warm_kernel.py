"""One warm Jupyter kernel per test process, shared by the notebook runs that test what a notebook
computes and writes (not the kernel's start or its isolation).

A fresh kernel costs 3-5 s of CPU before the first cell (interpreter, ipykernel, zmq, then the
library, matplotlib and numba's cached kernels); the suite ran ~25 such runs. Here one kernel is
started per process (per xdist worker), the heavy imports are done once, and before every
notebook the kernel is reset to a new session: the user namespace and the input history
cleared (``InteractiveShell.reset(new_session=True)``, which also restarts the execution count at
1), every figure closed, matplotlib's rcParams restored to those of the fresh kernel, and the
working folder set to the run's ``cwd`` (what papermill's ``cwd`` does for a new kernel). Imported
modules stay: the library is stateless between calls apart from its caches of deterministic
results, which a fresh kernel would fill from the same disk cache.

What still runs on kernels of its own: the batch (``scripts/figures_batch.py``, whose signal
and kill handling is about its kernels: tests/test_batch_faults.py), the portability check, the
run command's own entry point (``python -m formation_lib`` in test_run_command's failing-run
test), the IPC socket test and nbval.
"""

from __future__ import annotations

import atexit
import os

# papermill's nbformat import skips the IRI grammar: tests/conftest.py, loaded first
import papermill as pm

_RESET = """\
import os as _os, sys as _sys
import matplotlib as _mpl
import matplotlib.pyplot as _plt
_plt.close("all")
_mpl.rcParams.update(_sys.modules["_formation_lib_warm"].rc)
_os.chdir({cwd!r})
get_ipython().reset(new_session=True)
"""
"""Run with ``store_history=False`` (the reset restarts the count; this cell must not count)."""

_WARM_UP = """\
import sys, types
import matplotlib
import matplotlib.pyplot
import formation_lib.studies.experiments, formation_lib.studies.paper_scenario
import formation_lib.notebook_contract, formation_lib.viz.plotting
formation_lib.studies.experiments.single_robot_run(t_final=0.01)
sys.modules["_formation_lib_warm"] = types.SimpleNamespace(rc=matplotlib.rcParams.copy())
"""
"""The imports every notebook makes and one short run (loads numba's cached scalar kernel);
the rcParams of the fresh kernel (ipykernel's inline backend settings) are kept for the reset."""


class KernelFailed(RuntimeError):
    """The warm kernel did not answer a preparation cell."""


class WarmKernel:
    """A started kernel (papermill makes its own client per notebook)."""

    def __init__(self) -> None:
        self.km = None

    def _start(self) -> None:
        from formation_lib.runner import kernel_manager_class

        self.km = kernel_manager_class()(kernel_name="python3")
        self.km.start_kernel(env=dict(os.environ, FORMATION_LIB_COMPILE_NOTICE="0"))
        self._run(_WARM_UP)

    def _run(self, code: str) -> None:
        # a client per call: a client's sockets belong to the event loop they were made on,
        # and papermill's run in between may leave another loop current
        kc = self.km.client()
        kc.start_channels()
        try:
            kc.wait_for_ready(timeout=120)
            reply = kc.execute_interactive(code, store_history=False, timeout=300,
                                           output_hook=lambda msg: None)
        finally:
            kc.stop_channels()
        if reply["content"]["status"] != "ok":
            content = reply["content"]
            raise KernelFailed(f"{content.get('ename')}: {content.get('evalue')}")

    def prepare(self, cwd: str | os.PathLike) -> None:
        """A live kernel in a new session, working in ``cwd``."""
        if self.km is None or not self.km.is_alive():
            self.shutdown()
            self._start()
        self._run(_RESET.format(cwd=os.fspath(cwd)))

    def shutdown(self) -> None:
        if self.km is not None:
            if self.km.is_alive():
                self.km.shutdown_kernel(now=True)
            self.km = None


def execute_notebook(input_path, output_path, *, parameters=None, cwd=None, **kwargs):
    """``papermill.execute_notebook`` on this process's warm kernel (same arguments; a
    ``kernel_manager_class`` or ``shutdown_kernel`` is moot: papermill does not own the kernel)."""
    _KERNEL.prepare(cwd if cwd is not None else os.getcwd())
    kwargs.pop("kernel_manager_class", None)
    kwargs.pop("shutdown_kernel", None)
    kwargs.setdefault("kernel_name", "python3")
    kwargs.setdefault("progress_bar", False)
    return _PAPERMILL_EXECUTE(input_path, output_path, parameters=parameters, cwd=cwd,
                              km=_KERNEL.km, **kwargs)


def patch(monkeypatch) -> None:
    """Route ``papermill.execute_notebook`` (as the run command calls it) to the warm kernel."""
    monkeypatch.setattr(pm, "execute_notebook", execute_notebook)


_KERNEL = WarmKernel()
atexit.register(_KERNEL.shutdown)
_PAPERMILL_EXECUTE = pm.execute_notebook
