"""The shipped engine is inference only: no module under magic_mirror_addon/ imports torch (issue 15).

Read with ``ast`` (not by importing), so an ``import torch`` inside a function, which an import test
would not reach, still fails here; the training lives in magic_mirror_dev/train/.
"""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ENGINE = ROOT / "magic_mirror_addon"
HEAVY = ("torch", "torchvision", "lightning")


def torch_imports(path: Path, root: Path = ROOT) -> list[str]:
    """'file:line module' for each import of a training framework in a Python file."""
    hits = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        for n in names:
            if n.split(".")[0] in HEAVY:
                hits.append(f"{path.relative_to(root)}:{node.lineno} {n}")
    return hits


def test_the_checker_sees_a_lazy_torch_import(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("import numpy\ndef f():\n    import torch.nn as nn\n    from torch import optim\n    from .torch_free import x\n")
    assert [h.split(" ", 1)[1] for h in torch_imports(f, tmp_path)] == ["torch.nn", "torch"]


def test_no_module_of_the_engine_imports_torch():
    files = sorted(ENGINE.rglob("*.py"))
    assert len(files) > 50
    hits = [h for f in files for h in torch_imports(f)]
    assert hits == [], "torch belongs in magic_mirror_dev/train/: " + ", ".join(hits)


def test_training_commands_come_from_the_development_package():
    from magic_mirror_addon.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    for name in ("train-translator", "synthesize-caricature-data"):
        assert sub.choices[name].get_default("func").__module__.startswith("magic_mirror_dev.train"), name


def test_without_the_development_package_the_commands_say_so(tmp_path):
    # the engine alone, as the extension zip ships it: a copy with no magic_mirror_dev beside it
    shutil.copytree(ENGINE, tmp_path / "magic_mirror_addon", ignore=shutil.ignore_patterns("__pycache__"))
    r = subprocess.run([sys.executable, "-m", "magic_mirror_addon", "train-translator", "--quick"], cwd=str(tmp_path),
                       capture_output=True, text=True, timeout=120, env=dict(os.environ, PYTHONPATH=str(tmp_path)))
    assert r.returncode == 1, r.stderr[-800:]
    assert "error:" in r.stderr and "development command" in r.stderr and "torch" not in r.stdout
