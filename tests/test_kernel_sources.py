"""The compiled kernels' disk cache is keyed by the sources they are compiled from (issue 18).

numba keys a cached function by its own file only, so the kernels live in a folder named by
``engine.shared_source_digest``: a module the kernels compile in but the digest does not hash
would, once edited, load stale machine code. This walks the kernels' imports and checks that
the digest reads every formation_lib module they reach.
"""

import ast
import builtins
from pathlib import Path

import formation_lib
from formation_lib.sim import _layout, engine

ROOT = Path(formation_lib.__file__).parent
KERNELS = ("sim/_kernel.py", "sim/_vkernel.py")


def _imports(path: Path) -> set[Path]:
    """The formation_lib modules ``path`` imports (at any level: the kernels import lazily)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.ImportFrom) and node.module:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        for name in names:
            if name.startswith("formation_lib."):
                rel = Path(*name.split(".")[1:])
                for candidate in (ROOT / rel.with_suffix(".py"), ROOT / rel / "__init__.py"):
                    if candidate.is_file():
                        out.add(candidate)
    return out


def _reached() -> set[Path]:
    todo, seen = [ROOT / k for k in KERNELS], set()
    while todo:
        path = todo.pop()
        if path in seen:
            continue
        seen.add(path)
        # the Python side of the vectorised kernel's run() imports these: drivers (threads,
        # progress bar), never compiled in
        todo.extend(p for p in _imports(path) if p.name not in ("engine.py", "progress.py"))
    return seen - {ROOT / k for k in KERNELS} - {ROOT / "sim" / "__init__.py",
                                                  ROOT / "__init__.py"}


def test_the_shared_digest_reads_every_module_the_kernels_compile_from(monkeypatch):
    read = []
    real_open = builtins.open

    def spy(path, *args, **kwargs):
        read.append(Path(path).resolve())
        return real_open(path, *args, **kwargs)

    monkeypatch.setattr(engine, "open", spy, raising=False)
    engine.shared_source_digest()
    reached = {p.resolve() for p in _reached()}
    assert {p.name for p in reached} >= {f"{m}.py" for m in _layout.EQUATION_MODULES}
    missing = sorted(str(p.relative_to(ROOT.resolve())) for p in reached - set(read))
    assert not missing, f"modules the kernels compile from, not in the digest: {missing}"
