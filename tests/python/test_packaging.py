"""What a user gets from `pip install .`: the package, its extension, the stub, the console script."""
from __future__ import annotations

import ast
import os
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import excavision as ev
from excavision import _core


def test_public_names():
    for name in ev.__all__:
        assert hasattr(ev, name), name
    for name in ("Catalog", "Camera", "Config", "io", "__version__"):
        assert name in ev.__all__


def test_wheel_holds_only_the_package_and_extension():
    files = [str(f) for f in (metadata.files("excavision") or [])]
    assert any(f.startswith("excavision/_core") and f.endswith(".so") for f in files) or _is_editable()
    assert not [f for f in files if f.startswith(("include/", "lib/")) or "/cmake/" in f or f.endswith(".hpp")]


def _is_editable() -> bool:
    return "site-packages" not in str(Path(_core.__file__))


def test_stub_lists_every_native_name():
    stub = Path(ev.__file__).with_name("_core.pyi")
    tree = ast.parse(stub.read_text())
    declared = {n.name for n in tree.body if isinstance(n, (ast.ClassDef, ast.FunctionDef))}
    declared |= {t.id for n in tree.body if isinstance(n, (ast.Assign, ast.AnnAssign))
                 for t in (n.targets if isinstance(n, ast.Assign) else [n.target]) if isinstance(t, ast.Name)}
    native = {n for n in dir(_core) if not n.startswith("_")} | {"__version__"}
    missing = native - declared
    assert not missing, f"_core.pyi lacks {sorted(missing)}: run `python scripts/gen_stubs.py`"
    io_stub = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "io")
    io_declared = {n.name for n in io_stub.body if isinstance(n, ast.FunctionDef)}
    assert {n for n in dir(_core.io) if not n.startswith("_")} <= io_declared


def _cli(*args: str) -> subprocess.CompletedProcess:
    exe = Path(sys.executable).with_name("excavision")
    # An editable install with rebuild-on-import (scikit-build-core's editable.rebuild) prints its
    # build log on stdout at every import unless told not to; the CLI's own output is compared.
    env = {**os.environ, "SKBUILD_EDITABLE_VERBOSE": "0"}
    return subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=120, env=env)


def test_console_script_version_proves_native_import():
    r = _cli("--version")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"excavision {_core.__version__}"


def test_config_dump_round_trips(tmp_path):
    r = _cli("config", "dump")
    assert r.returncode == 0, r.stderr
    path = tmp_path / "c.toml"
    path.write_text(r.stdout)
    assert ev.Config.from_toml(path) == ev.Config()
    assert _cli("config", "dump", "--out", str(path)).returncode != 0  # exists, no --force
    assert _cli("config", "dump", "--out", str(path), "--force").returncode == 0
    path.write_text("[segment]\nconnectivity = 5\n")
    r = _cli("config", "dump", "--config", str(path))
    assert r.returncode != 0 and "connectivity" in (r.stderr + r.stdout)


def test_broken_native_import_says_how_to_rebuild(tmp_path):
    """Copy the Python sources without the extension: the import error must say how to rebuild."""
    import shutil

    pkg = tmp_path / "excavision"
    shutil.copytree(Path(ev.__file__).parent, pkg, ignore=shutil.ignore_patterns("*.so", "__pycache__"))
    # -S: no site hooks, so an editable install cannot redirect the import to the real package.
    r = subprocess.run([sys.executable, "-S", "-c", "import excavision"], cwd=tmp_path, capture_output=True, text=True,
                       env={"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin"})
    assert r.returncode != 0
    assert "pip install" in r.stderr and "excavision._core" in r.stderr
