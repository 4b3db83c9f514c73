"""The import graph has no cycle, between rooms (folders and top-level modules) or single modules, and
no `_private` name is used across modules (tools/import_graph.py)."""

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def ig():
    spec = importlib.util.spec_from_file_location("import_graph", ROOT / "tools" / "import_graph.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["import_graph"] = mod  # dataclasses resolve their module by name
    spec.loader.exec_module(mod)
    yield mod
    sys.modules.pop("import_graph", None)


@pytest.fixture(scope="module")
def project_graph(ig):
    """The project's import graph, read once for the module's tests (they only read it)."""
    return ig.build_graph()


@pytest.mark.slow
def test_no_cycle_between_folders(ig, project_graph):
    g = project_graph
    assert ig.cycles(g) == [], ig.text(g)


@pytest.mark.slow
def test_lower_rooms_do_not_import_their_importers(project_graph):
    e = project_graph.edges
    assert "fcsitl.design" not in e["fcsitl.analysis"]  # analysis is below design
    assert "fcsitl.sitl" not in e["fcsitl.plant"]  # the orchestrator imports the plant, not the reverse
    assert "fcsitl.sitl" in e["fcsitl.cli"] and "fcsitl.plant" in e["fcsitl.sitl"]  # the graph is read at all
    assert not any(b.startswith("fcsitl") for a, bs in e.items() if a.startswith("firmware_model") for b in bs)


def test_a_cycle_is_found_even_through_a_lazy_import(ig, tmp_path):
    pkg = tmp_path / "pkg"
    for d in ("a", "b", "c"):
        (pkg / d).mkdir(parents=True)
        (pkg / d / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "a" / "x.py").write_text("from ..b import y\n")
    (pkg / "b" / "y.py").write_text("from pkg.c.z import f\n")
    (pkg / "c" / "z.py").write_text("def f():\n    from ..a import x  # lazy\n    return x\n")
    g = ig.build_graph(tmp_path, ("pkg",))
    assert ig.cycles(g) == [["pkg.a", "pkg.b", "pkg.c"]]
    assert "CYCLE: pkg/a <-> pkg/b <-> pkg/c" in ig.text(g)
    # without the lazy import there is none
    (pkg / "c" / "z.py").write_text("def f():\n    return 1\n")
    assert ig.cycles(ig.build_graph(tmp_path, ("pkg",))) == []


def test_command_line_check_passes_on_the_project():
    r = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "import_graph.py"), "--check"], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert "no cycle between rooms" in r.stdout


def test_architecture_doc_shows_the_current_graph(ig, project_graph):
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    assert ig.docs_block(project_graph) in text, "the graph changed: run python tools/import_graph.py --write-docs"
    assert (ROOT / "docs" / "figures" / "import_graph.png").is_file()


@pytest.mark.slow
def test_no_cycle_between_modules(ig):
    """No file imports a file that imports it (directly or around a circle), lazy imports included."""
    g = ig.build_graph(level="module")
    assert ig.cycles(g) == [], ig.text(g)
    assert "fcsitl.sitl.processes" in g.edges["fcsitl.sitl.run"]  # the graph is read at module grain


@pytest.mark.slow
def test_command_line_module_check_passes_on_the_project():
    r = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "import_graph.py"), "--level", "module", "--check"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stdout + r.stderr


def test_a_module_cycle_inside_one_folder_is_found(ig, tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "a").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "a" / "__init__.py").write_text("")
    (pkg / "a" / "x.py").write_text("from .y import f\n")
    (pkg / "a" / "y.py").write_text("def f():\n    from . import x  # lazy\n    return x\n")
    assert ig.cycles(ig.build_graph(tmp_path, ("pkg",))) == []  # one room at folder level
    assert ig.cycles(ig.build_graph(tmp_path, ("pkg",), level="module")) == [["pkg.a.x", "pkg.a.y"]]


def test_private_uses_are_found_in_both_forms(ig, tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "_impl.py").write_text("VALUE = 1\n")  # a private module: importing it is not a private name
    (pkg / "m.py").write_text("_hidden = 1\n__dunder__ = 2\n\n\ndef public():\n    return _hidden\n")
    (pkg / "user.py").write_text(
        "from . import m\n"
        "from ._impl import VALUE\n"
        "from .m import __dunder__, _hidden, public\n"
        "\n\nclass K:\n    def f(self):\n        return self._own, m._hidden, m.public, VALUE, __dunder__, _hidden, public\n"
    )
    tests = tmp_path / "tests"
    tests.mkdir()
    (tests / "test_x.py").write_text("import pkg.m as mm\n\nx = mm._hidden\n")
    assert ig.private_uses(tmp_path, ("pkg",), ("tests",)) == [
        "pkg/user.py:3: pkg.m._hidden",
        "pkg/user.py:8: pkg.m._hidden",
        "tests/test_x.py:3: pkg.m._hidden",
    ]


@pytest.mark.slow
def test_command_line_private_check_passes_on_the_project():
    r = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "import_graph.py"), "--private", "--check"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert "no _private name used across modules" in r.stdout


def test_an_import_of_a_module_that_does_not_exist_is_found(ig, tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "a" / "b").mkdir(parents=True)
    for f in ("__init__.py", "a/__init__.py", "a/b/__init__.py", "m.py"):
        (pkg / f).write_text("")
    # one dot short after a move into a sub-package: pkg.a.m instead of pkg.m, in a lazy import
    (pkg / "a" / "b" / "x.py").write_text("def f():\n    from ..m import g\n    from ...m import h\n    return g, h\n")
    assert ig.unresolved_imports(tmp_path, ("pkg",)) == ["pkg/a/b/x.py:2: pkg.a.m"]
    assert ig.unresolved_imports() == []  # the project itself
