"""The package's layers point one way: data and configs below models, models below the tracker, the
tracker below training. An import against that direction (e.g. the tracker reading a checkpoint
through pfjax.train) is an error here, whether at module level or inside a function."""
import ast
from pathlib import Path

PFJAX = Path(__file__).resolve().parent.parent / "pfjax"
# package -> packages it must not import
FORBIDDEN = {
    "configs": ("models", "tracker", "train", "data", "eval"),
    "data": ("models", "tracker", "train"),
    "models": ("tracker", "train"),
    "tracker": ("train",),
    "eval": ("models", "tracker", "train"),
}


def imported_modules(path: Path) -> set:
    mods = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            mods.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            mods.add(node.module)
            if node.module == "pfjax":   # from pfjax import train
                mods.update(f"pfjax.{a.name}" for a in node.names)
    return mods


def test_no_import_against_the_layers():
    bad = []
    for pkg, forbidden in FORBIDDEN.items():
        for path in sorted((PFJAX / pkg).rglob("*.py")):
            for mod in imported_modules(path):
                parts = mod.split(".")
                if parts[0] == "pfjax" and len(parts) > 1 and parts[1] in forbidden:
                    bad.append(f"{path.relative_to(PFJAX.parent)} imports {mod}")
    assert not bad, "\n".join(bad)


def test_the_checker_sees_function_level_imports(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("def f():\n    from pfjax.train.checkpoint import load_params\n    from pfjax import train\n")
    assert {"pfjax.train.checkpoint", "pfjax.train"} <= imported_modules(f)
