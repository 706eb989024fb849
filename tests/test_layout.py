"""The architecture's import rules, read from the source (every import statement, also inside
functions): ``codegen`` never imports ``hil``; ``firmware`` (data) imports neither; the
identification (``hil.ident``) never imports the simulation (``hil.sim``): a measurement set on
disk is all that passes between them; nothing imports ``tests`` or ``bench``."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _imports(path: Path, root: Path = ROOT) -> set[str]:
    """Absolute names of every module ``path`` imports (relative imports resolved against its
    place under ``root``)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    rel = path.relative_to(root).with_suffix("")
    pkg = list(rel.parts[:-1]) if rel.name != "__init__" else list(rel.parts[:-1])
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg[:len(pkg) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)
    return out


def _modules(top: str):
    return sorted((ROOT / top).rglob("*.py"))


RULES = [
    ("codegen", ("hil", "tests", "bench")),
    ("firmware", ("codegen", "hil", "tests", "bench")),
    ("hil/ident", ("hil.sim", "tests", "bench")),
    ("hil/target", ("hil.sim", "hil.ident", "tests", "bench")),
    ("hil/sim", ("hil.ident", "tests", "bench")),
]


@pytest.mark.parametrize("top,forbidden", RULES, ids=[r[0] for r in RULES])
def test_import_direction(top, forbidden):
    bad = []
    files = _modules(top)
    assert files, top
    for f in files:
        for name in _imports(f):
            if any(name == p or name.startswith(p + ".") for p in forbidden):
                bad.append(f"{f.relative_to(ROOT)} imports {name}")
    assert not bad, "\n".join(bad)


def test_the_rule_checker_sees_relative_and_nested_imports(tmp_path):
    """The checker itself can fail: a relative import and one inside a function are found. The
    probe lives in a copy of the layout under tmp_path, never in the checkout (parallel test
    workers read the checkout)."""
    probe = tmp_path / "hil" / "ident" / "_probe_layout.py"
    probe.parent.mkdir(parents=True)
    probe.write_text("def f():\n    from ..sim import sil\n    import hil.sim.rig\n")
    names = _imports(probe, root=tmp_path)
    assert "hil.sim" in names and "hil.sim.sil" in names and "hil.sim.rig" in names
