"""numba's cache is keyed on every source the compiled path reads (model/_jit.py)."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import model
from model import _jit

MODEL = Path(model.__file__).resolve().parent


def _is_jitted(fn: ast.FunctionDef) -> bool:
    for d in fn.decorator_list:
        call = d.func if isinstance(d, ast.Call) else d
        if isinstance(call, ast.Name) and call.id == "jit":
            return True
    return False


def _model_imports(tree: ast.Module) -> dict[str, str]:
    """Names bound by ``from .x import a`` / ``from . import x``: name -> model module file."""
    out: dict[str, str] = {}
    for node in tree.body:
        if isinstance(node, ast.ImportFrom) and (node.level == 1 or (node.module or "").startswith("model")):
            mod = (node.module or "").removeprefix("model").lstrip(".")
            for a in node.names:
                target = mod if mod else a.name
                out[a.asname or a.name] = target.split(".")[0] + ".py"
    return out


def _loads(node: ast.AST) -> set[str]:
    return {n.id for n in ast.walk(node) if isinstance(n, ast.Name)}


def _modules_read_by_compiled_code(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    imported = _model_imports(tree)
    # module-level names and what their definitions read (a constant built from an import counts)
    defs: dict[str, set[str]] = {}
    for node in tree.body:
        if isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for t in targets:
                for name in _loads(t):
                    defs[name] = _loads(node.value) if node.value is not None else set()
    needed: set[str] = set()
    for node in tree.body:
        if isinstance(node, ast.FunctionDef) and _is_jitted(node):
            todo, seen = list(_loads(node)), set()
            while todo:
                name = todo.pop()
                if name in seen:
                    continue
                seen.add(name)
                if name in imported:
                    needed.add(imported[name])
                todo.extend(defs.get(name, ()))
    return needed


def test_every_module_the_compiled_code_reads_is_in_the_key():
    for name in _jit.SOURCES:
        assert (MODEL / name).exists(), name
        needed = _modules_read_by_compiled_code(MODEL / name)
        missing = needed - set(_jit.SOURCES)
        assert not missing, f"{name}'s compiled functions read {missing}: add them to model._jit.SOURCES"
    # and every module with compiled functions is listed
    for path in MODEL.glob("*.py"):
        tree = ast.parse(path.read_text())
        jitted = [n.name for n in tree.body if isinstance(n, ast.FunctionDef) and _is_jitted(n)]
        assert not jitted or path.name in _jit.SOURCES, (path.name, jitted)


def test_the_key_follows_every_source():
    texts = [(MODEL / name).read_bytes() for name in _jit.SOURCES]
    assert _jit.cache_key(texts) == _jit.KEY
    for k in range(len(texts)):
        changed = list(texts)
        changed[k] = changed[k] + b"\n# changed\n"
        assert _jit.cache_key(changed) != _jit.KEY, _jit.SOURCES[k]


def _cache_path(env: dict[str, str]) -> str:
    code = "import model.compiled as C; print(C.integrate_chunk._cache._cache_path)"
    out = subprocess.run(
        [sys.executable, "-c", code], check=True, capture_output=True, text=True, env=env, cwd=MODEL.parent
    )
    return out.stdout.strip()


def test_the_cache_lives_in_a_keyed_directory_under_numba_cache_dir(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    default = _cache_path(env)
    assert Path(default).parent.name == f"apu-servo-{_jit.KEY}"
    user = _cache_path({**env, "NUMBA_CACHE_DIR": str(tmp_path)})
    assert Path(user).parent == tmp_path / f"apu-servo-{_jit.KEY}"


def test_other_numba_users_keep_their_cache_dir():
    from numba.core import config

    assert os.environ.get("NUMBA_CACHE_DIR", "") == config.CACHE_DIR


def test_a_live_step_and_a_callers_own_times_use_the_warm_up_s_machine_code():
    """The warm-up (one simulate) compiles or loads the driver and the series once: a live
    session's advance() and a simulate() given its own writable sample times take the same
    argument types, so neither compiles them again (half a minute, in a server's own process)."""
    import numpy as np

    from model import Scenario, ServoParams, compiled, simulate
    from model.system import advance, initial_state, make_context, warm_up

    warm_up()
    before = (len(compiled.integrate_chunk.signatures), len(compiled.series_into.signatures))
    p, sc = ServoParams(), Scenario(kind="angle_step", t_end=0.2)
    ctx = make_context(p, sc)
    advance(ctx, initial_state(ctx), 0, 0.0, 0.01)
    simulate(p, sc, t_eval=np.linspace(0.0, 0.2, 41))
    after = (len(compiled.integrate_chunk.signatures), len(compiled.series_into.signatures))
    assert after == before, "a second machine code was compiled for a writable array"
