"""Regenerate python/excavision/_core.pyi from the built module (dev tool: pip install pybind11-stubgen).

Native submodules (e.g. `_core.io`) are folded into the single stub as classes of static methods,
so that no `_core/` directory sits beside the extension. tests/python/test_packaging.py fails when
a native name is missing from the stub.
"""
import ast
import pathlib
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[1]
with tempfile.TemporaryDirectory() as tmp:
    subprocess.run([sys.executable, "-m", "pybind11_stubgen", "excavision._core", "-o", tmp], check=True,
                   capture_output=True)
    pkg = pathlib.Path(tmp) / "excavision" / "_core"
    main = (pkg / "__init__.pyi").read_text()
    lines = [ln for ln in main.splitlines() if not ln.startswith("from . import ")]
    out = "\n".join(lines) + "\n"
    for sub in sorted(pkg.glob("*.pyi")):
        if sub.stem == "__init__":
            continue
        tree = ast.parse(sub.read_text())
        body = []
        for node in tree.body:
            if isinstance(node, ast.FunctionDef):
                seg = ast.get_source_segment(sub.read_text(), node)
                body.append("    @staticmethod\n" + "\n".join("    " + ln for ln in seg.splitlines()))
        out += f"\nclass {sub.stem}:\n    \"\"\"Submodule excavision._core.{sub.stem}.\"\"\"\n" + "\n".join(body) + "\n"
(ROOT / "python" / "excavision" / "_core.pyi").write_text(out)
(ROOT / "python" / "excavision" / "py.typed").touch()
print("wrote python/excavision/_core.pyi")
