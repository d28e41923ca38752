"""The shipped engine imports without Blender or torch, its imports flow one way, and its errors
share one base class.

Each engine module is imported in a fresh interpreter (so nothing an earlier test imported counts)
and must leave ``bpy`` and ``torch`` out of ``sys.modules``: the engine never imports bpy, and torch
only in the training modules (``train*.py``), which are skipped here; everything else, inference
included, loads without them.
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
ENGINE = ROOT / "magic_mirror_addon"


def engine_modules() -> list[str]:
    mods = []
    for path in sorted(ENGINE.rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__main__":
            continue  # runs the CLI
        if parts[-1] == "__init__":
            parts = parts[:-1]
        if parts[-1].startswith("train"):
            continue  # training modules (torch)
        mods.append(".".join(parts))
    return mods


def test_engine_modules_found():
    mods = engine_modules()
    assert "magic_mirror_addon.errors" in mods and "magic_mirror_addon.enroll.pipeline" in mods
    assert not any(m.startswith("magic_mirror_dev") for m in mods)


def test_importing_every_engine_module_leaves_out_bpy_and_torch():
    code = (
        "import importlib, json, sys\n"
        f"mods = {engine_modules()!r}\n"
        "bad = {}\n"
        "for m in mods:\n"
        "    importlib.import_module(m)\n"
        "    hit = [x for x in ('bpy', 'torch', 'magic_mirror_dev') if x in sys.modules]\n"
        "    if hit: bad[m] = hit; break\n"
        "print(json.dumps(bad))\n"
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", code], cwd=str(ROOT), env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads(out.stdout.strip().splitlines()[-1]) == {}


# The engine's layers, bottom first: a module may import only from its own unit or from a lower
# layer (units in one layer never import each other). The stages run face -> head -> enroll ->
# track -> translate -> bake; the photo texture sits below the head and the enrollment that use it,
# the caricature texture above the enrollment it reads; the commands sit at the top.
LAYERS = [
    {"errors", "media_types", "threads", "camera"},
    {"paths", "mesh", "checks", "atomic"},  # checks, atomic: what every command checks first and how it writes
    {"texture"},
    {"face"},
    {"head"},
    {"performance"},
    {"enroll"},
    {"caricature_texture", "track"},
    {"translate"},
    {"bake"},
    {"setup_models", "headless", "rebuild_head", "bench", "dev_commands"},
    {"cli"},
    {"demo", "__main__"},  # the demo runs the commands through cli.main
]


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    """module -> the engine modules it imports (at the top or inside a function), from the source."""
    paths = {module_name(p): p for p in ENGINE.rglob("*.py")}
    graph = {}
    for name, path in paths.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        out = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parent = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(parent + ([node.module] if node.module else []))
                # ``from .x import y``: the module x.y where y is one, else x
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in paths else base for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                continue
            for t in targets:
                while t and t not in paths:
                    t = t.rpartition(".")[0]
                if t and t != name:
                    out.add(t)
        graph[name] = out
    return graph


def unit(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def layer_of(u: str) -> int:
    for k, layer in enumerate(LAYERS):
        if u in layer:
            return k
    raise AssertionError(f"magic_mirror_addon/{u} is in no layer of LAYERS: place it (tests/test_engine_imports.py)")


def test_import_graph_sees_the_engines_imports():
    graph = import_graph()
    assert {"magic_mirror_addon.head", "magic_mirror_addon.mesh.rig"} <= graph["magic_mirror_addon.track.model"]
    assert "magic_mirror_addon.texture.fill" in graph["magic_mirror_addon.enroll.pipeline"]  # a function-level import
    assert "magic_mirror_addon.errors" in graph["magic_mirror_addon.paths"]


def test_imports_flow_one_way_down_the_stages():
    graph = import_graph()
    up = [f"{a} -> {b}" for a, targets in graph.items() for b in targets
          if unit(a) != unit(b) and layer_of(unit(b)) >= layer_of(unit(a))]
    assert not up, "imports that reach the same or a higher layer:\n" + "\n".join(sorted(up))


def test_no_import_cycles_between_engine_files():
    graph = import_graph()
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"


def _code_strings(tree: ast.AST) -> list[str]:
    """The string constants of a module's code (docstrings left out: they may name any file)."""
    docs = {id(n.body[0].value) for n in ast.walk(tree)
            if isinstance(n, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and n.body
            and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
    return [n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)
            and id(n) not in docs]


def test_no_stage_package_reaches_the_blender_layer_or_the_tools():
    """Only the command modules at the top (headless.py, rebuild_head.py) run operators/ or tools/."""
    hits = []
    for path in ENGINE.rglob("*.py"):
        tree = ast.parse(path.read_text(), str(path))
        names = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
        names += [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level == 0]
        strings = [s for s in _code_strings(tree) if s.split("/")[0] in ("operators", "tools")]
        reach = [m for m in names if m.split(".")[0] in ("operators", "tools")] + strings
        if reach and path.parent != ENGINE:
            hits.append(f"{path.relative_to(ROOT)}: {reach}")
        if path.name in ("headless.py", "rebuild_head.py"):
            assert reach, f"{path.name} no longer names what it runs: update this test"
    assert not hits, hits


def test_every_engine_error_is_a_magic_mirror_error():
    from magic_mirror_addon import errors
    from magic_mirror_addon.enroll import EnrollmentCancelled, EnrollmentError
    from magic_mirror_addon.face import MediaError
    from magic_mirror_addon.head import HeadModelError
    from magic_mirror_addon.paths import ModelFileError

    for cls in (EnrollmentCancelled, EnrollmentError, MediaError, HeadModelError, ModelFileError, errors.Cancelled):
        assert issubclass(cls, errors.MagicMirrorError), cls
    assert issubclass(EnrollmentCancelled, errors.Cancelled)
    # the old bases still hold, so existing `except ValueError` / `except RuntimeError` keep working
    assert issubclass(MediaError, ValueError) and issubclass(ModelFileError, RuntimeError)


def test_bench_stages_come_from_the_development_package():
    from magic_mirror_dev.bench import stages

    assert {"landmarks", "head", "enroll", "enroll_assets"} <= set(stages())


@pytest.mark.parametrize("argv", [["bench", "no_such_stage"]])
def test_bench_unknown_stage_is_a_clear_error(argv):
    out = subprocess.run([sys.executable, "-m", "magic_mirror_addon", *argv], cwd=str(ROOT), capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 2
    assert "unknown bench stage" in out.stderr and "enroll" in out.stderr
