"""The shape of the code: import layers, a lazy public API, no private names across modules,
a clean lint, and modules and functions of a readable size."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
HAND_WRITTEN = [p for p in sorted([*(ROOT / "engine").rglob("*.py"), *(ROOT / "tui").rglob("*.py")])
                if p.name != "generated.py"]
MAX_MODULE_LINES = 420
MAX_FUNCTION_LINES = 85


def _fresh(code: str) -> set[str]:
    """The top-level packages in sys.modules after running `code` in a fresh interpreter."""
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys\nprint(' '.join(sorted(sys.modules)))"],
                         cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return {m.split(".")[0] for m in out.split()}


def test_import_contracts_hold():
    """pyproject.toml's import-linter contracts: engine layers, no UI in the engine, no
    textual in the batch commands."""
    res = subprocess.run([str(BIN / "lint-imports"), "--no-cache"], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-2000:]
    assert "BROKEN" not in res.stdout and res.stdout.count("KEPT") >= 3


def test_import_engine_is_lazy():
    loaded = _fresh("import engine")
    assert not loaded & {"numba", "torch", "textual", "scipy"}, loaded & {"numba", "torch", "textual", "scipy"}


@pytest.mark.parametrize("module", ["engine.synthesis.pipeline", "engine.evaluation.study", "tui.batch",
                                    "tui.batch_study", "tui.cli"])
def test_batch_paths_never_load_textual(module):
    assert "textual" not in _fresh(f"import {module}")


def test_every_public_name_resolves():
    code = "import engine\nfor n in engine.__all__:\n    getattr(engine, n)\nprint('ok')"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]


def test_no_private_names_across_modules():
    bad = []
    for path in HAND_WRITTEN:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] in ("engine", "tui"):
                bad += [f"{path.relative_to(ROOT)}:{node.lineno} {a.name}" for a in node.names
                        if a.name.startswith("_")]
    assert not bad, bad


def test_modules_and_functions_are_small():
    """No hand-written module over ~400 lines, no function over ~80, in the engine, the TUI, the
    tests and the benchmarks (the generated kernels excepted). A numba kernel splits into
    `inline="always"` helpers, which numba inlines before LLVM sees the loop."""
    big = []
    for path in [*HAND_WRITTEN, *sorted((ROOT / "tests").glob("*.py")), *sorted((ROOT / "bench").glob("*.py"))]:
        text = path.read_text()
        if len(text.splitlines()) > MAX_MODULE_LINES:
            big.append(f"{path.relative_to(ROOT)}: {len(text.splitlines())} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    big.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name}: {n} lines")
    assert not big, big


def test_ruff_is_clean():
    res = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", "."], cwd=ROOT,
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stdout[-3000:]
