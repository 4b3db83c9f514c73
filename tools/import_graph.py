#!/usr/bin/env python
"""The import graph of the project's packages, at folder level, and its cycles.

Reads every ``.py`` file of the packages with :mod:`ast` (nothing is imported or run), resolves
relative imports, and folds modules into *rooms*: a sub-package (``fcsitl/analysis``,
``firmware_model/link``) is one room, a top-level module (``fcsitl/airframe.py``) is its own
room, and a package's ``__init__`` is the room named after the package. Imports inside
functions count like top-level ones: a lazy import is still a dependency.

A cycle is a strongly connected group of two or more rooms (one room importing itself is just
the room's own modules using each other). ``--level module`` draws and checks single modules
instead (CI checks both levels: tests/test_import_graph.py).

``--check`` also fails on an import of a project module that does not exist (``from ..models.rotor
import f`` one dot short after a move: Python only notices when the line runs, which for a lazy
import inside a function may be never in the tests).

``--private`` lists every ``_private`` name used across modules: ``from mod import _name`` and
``mod._name`` where ``mod`` is a project module bound by an import, in the packages and in
``tests/`` and ``tools/`` (a private *module*, such as ``fcsitl/_version.py``, is not a name;
dunder names are not private). With ``--check`` any such use fails.

Usage::

    python tools/import_graph.py                 # edges and cycles as text
    python tools/import_graph.py --check         # exit 1 if there is a cycle
    python tools/import_graph.py --mermaid       # a mermaid flowchart on stdout
    python tools/import_graph.py --png docs/figures/import_graph.png
    python tools/import_graph.py --json
    python tools/import_graph.py --write-docs    # docs/architecture.md's graph and its PNG
    python tools/import_graph.py --package firmware_model --level module --check
    python tools/import_graph.py --level module --check   # no cycle between single modules
    python tools/import_graph.py --private --check       # no _private name used across modules
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("fcsitl", "firmware_model")
#: folders outside the packages whose files are checked as importers by :func:`private_uses`
IMPORTER_DIRS = ("tests", "tools")


@dataclass
class Graph:
    """Rooms and the imports between them (``edges[a]`` = rooms ``a`` imports, ``a`` excluded)."""

    nodes: set[str] = field(default_factory=set)
    edges: dict[str, set[str]] = field(default_factory=dict)
    #: (importer room, imported room) -> example "module:line" sites
    sites: dict[tuple[str, str], list[str]] = field(default_factory=dict)

    def add(self, a: str, b: str, site: str) -> None:
        self.nodes.update((a, b))
        if a == b:
            return
        self.edges.setdefault(a, set()).add(b)
        self.sites.setdefault((a, b), []).append(site)


def module_files(root: Path, packages: Iterable[str]) -> dict[str, Path]:
    """``{dotted module name: file}`` of every module of ``packages`` under ``root``."""
    out: dict[str, Path] = {}
    for pkg in packages:
        base = root / pkg
        for f in sorted(base.rglob("*.py")):
            rel = f.relative_to(root).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
    return out


def _is_package(name: str, files: Mapping[str, Path]) -> bool:
    f = files.get(name)
    return f is not None and f.name == "__init__.py"


def _import_target(node: ast.ImportFrom, pkg: str) -> str:
    """The absolute module an ``ImportFrom`` reads from (``pkg``: the importer's package)."""
    if not node.level:
        return node.module or ""
    base_parts = pkg.split(".")
    if node.level > 1:
        base_parts = base_parts[: len(base_parts) - (node.level - 1)]
    base = ".".join(base_parts)
    return f"{base}.{node.module}" if node.module else base


def imported_modules(name: str, path: Path, files: Mapping[str, Path]) -> list[tuple[str, int]]:
    """The project modules ``name`` (file ``path``) imports, with the line of each import."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    pkg = name if _is_package(name, files) else name.rpartition(".")[0]
    found: list[tuple[str, int]] = []

    def known(mod: str) -> str | None:
        # the longest prefix of ``mod`` that is a project module
        while mod and mod not in files:
            mod = mod.rpartition(".")[0]
        return mod or None

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                m = known(a.name)
                if m:
                    found.append((m, node.lineno))
        elif isinstance(node, ast.ImportFrom):
            target = _import_target(node, pkg)
            for a in node.names:
                sub = f"{target}.{a.name}"
                m = sub if sub in files else known(target)  # ``from pkg import submodule``
                if m:
                    found.append((m, node.lineno))
    return found


def unresolved_imports(root: Path = ROOT, packages: Iterable[str] = PACKAGES) -> list[str]:
    """Imports of project modules that do not exist, as ``file:line: module`` (lazy ones included)."""
    files = module_files(root, packages)
    tops = {p.split(".")[0] for p in packages}
    found: list[str] = []
    for name, path in files.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        pkg = name if _is_package(name, files) else name.rpartition(".")[0]
        site = str(path.relative_to(root))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                targets = [_import_target(node, pkg)]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                continue
            for t in targets:
                if t.split(".")[0] in tops and t not in files:
                    found.append(f"{site}:{node.lineno}: {t}")
    return found


def _is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def private_uses(
    root: Path = ROOT, packages: Iterable[str] = PACKAGES, importer_dirs: Iterable[str] = IMPORTER_DIRS
) -> list[str]:
    """Every use of a project module's ``_private`` name from another file, as ``file:line: module._name``.

    Two forms: ``from mod import _name`` (``_name`` not itself a module) and ``alias._name`` where
    ``alias`` is bound to a project module by an import in the same file (``import mod as alias``,
    ``from pkg import mod``). Attributes of objects (``self._x``) are not module names.
    """
    files = module_files(root, packages)
    found: list[str] = []
    sources = [f for pkg in packages for f in sorted((root / pkg).rglob("*.py"))]
    sources += [f for d in importer_dirs if (root / d).is_dir() for f in sorted((root / d).rglob("*.py"))]
    for path in sources:
        parts = list(path.relative_to(root).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts = parts[:-1]
        name = ".".join(parts)
        pkg = name if is_pkg else name.rpartition(".")[0]
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        aliases: dict[str, str] = {}  # local name -> project module
        site = str(path.relative_to(root))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    if a.name in files:
                        aliases[a.asname or a.name.split(".")[0]] = a.name if a.asname else a.name.split(".")[0]
            elif isinstance(node, ast.ImportFrom):
                target = _import_target(node, pkg)
                for a in node.names:
                    sub = f"{target}.{a.name}"
                    if sub in files:
                        aliases[a.asname or a.name] = sub
                    elif target in files and target != name and _is_private(a.name):
                        found.append(f"{site}:{node.lineno}: {target}.{a.name}")
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.value.id in aliases
                and aliases[node.value.id] != name
                and _is_private(node.attr)
                and f"{aliases[node.value.id]}.{node.attr}" not in files
            ):
                found.append(f"{site}:{node.lineno}: {aliases[node.value.id]}.{node.attr}")
    return sorted(set(found))


def room_of(module: str, level: str) -> str:
    """The room of a module: its top sub-package or top-level module (``level="folder"``)."""
    if level == "module":
        return module
    return ".".join(module.split(".")[:2])


def build_graph(root: Path = ROOT, packages: Iterable[str] = PACKAGES, level: str = "folder") -> Graph:
    """The import graph of ``packages`` (folder or module level)."""
    files = module_files(root, packages)
    g = Graph()
    for name, path in files.items():
        a = room_of(name, level)
        g.nodes.add(a)
        for mod, line in imported_modules(name, path, files):
            b = room_of(mod, level)
            g.add(a, b, f"{path.relative_to(root)}:{line}")
    return g


def cycles(g: Graph) -> list[list[str]]:
    """Strongly connected groups of two or more rooms (Tarjan), each sorted, largest first."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []
    counter = 0

    def visit(v: str) -> None:
        nonlocal counter
        index[v] = low[v] = counter
        counter += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(g.edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(max(1000, 4 * len(g.nodes) + 100))
    for v in sorted(g.nodes):
        if v not in index:
            visit(v)
    return sorted(out, key=lambda c: (-len(c), c))


def reduced(g: Graph) -> Graph:
    """The transitive reduction: ``a -> b`` is dropped when ``a`` reaches ``b`` through another room
    (edges inside a cycle are kept). Same rooms, same reachability, far fewer arrows."""
    reach: dict[str, set[str]] = {}

    def reachable(v: str, seen: frozenset[str]) -> set[str]:
        if v in reach:
            return reach[v]
        out: set[str] = set()
        for w in g.edges.get(v, ()):
            if w not in seen:
                out |= {w} | reachable(w, seen | {v})
        if not seen:
            reach[v] = out
        return out

    in_cycle = {v for c in cycles(g) for v in c}
    r = Graph(nodes=set(g.nodes))
    for a, bs in g.edges.items():
        for b in bs:
            via_other = any(b in reachable(c, frozenset({a})) for c in bs if c != b)
            if not via_other or (a in in_cycle and b in in_cycle):
                r.add(a, b, g.sites[(a, b)][0])
    return r


def layers(g: Graph) -> dict[str, int]:
    """Layer of each room: 0 for rooms importing nothing, else 1 + the highest layer imported
    (rooms of one cycle share a layer)."""
    comp_of = {v: i for i, c in enumerate(cycles(g)) for v in c}
    memo: dict[str, int] = {}

    def depth(v: str, seen: frozenset[str]) -> int:
        if v in memo:
            return memo[v]
        deps = [w for w in g.edges.get(v, ()) if w not in seen and comp_of.get(w, w) != comp_of.get(v, v)]
        d = 1 + max((depth(w, seen | {v}) for w in deps), default=-1)
        memo[v] = d
        return d

    return {v: depth(v, frozenset()) for v in sorted(g.nodes)}


def _label(room: str) -> str:
    return room.replace(".", "/") if "." in room else f"{room}/__init__"


def mermaid(g: Graph) -> str:
    """A mermaid ``flowchart`` of the graph (importer --> imported)."""
    ids = {v: f"n{i}" for i, v in enumerate(sorted(g.nodes))}
    lines = ["flowchart TD"]
    for v in sorted(g.nodes):
        lines.append(f'    {ids[v]}["{_label(v)}"]')
    for a in sorted(g.edges):
        for b in sorted(g.edges[a]):
            lines.append(f"    {ids[a]} --> {ids[b]}")
    return "\n".join(lines) + "\n"


def text(g: Graph) -> str:
    """The edges (importer -> imported rooms) and the cycles, as plain text."""
    out = []
    for a in sorted(g.nodes):
        deps = sorted(g.edges.get(a, ()))
        out.append(f"{_label(a)} -> {', '.join(_label(b) for b in deps) if deps else '(nothing)'}")
    cyc = cycles(g)
    out.append("")
    if cyc:
        for c in cyc:
            out.append("CYCLE: " + " <-> ".join(_label(v) for v in c))
            for a in c:
                for b in sorted(g.edges.get(a, ())):
                    if b in c:
                        out.append(f"    {_label(a)} -> {_label(b)}: {', '.join(g.sites[(a, b)][:3])}")
    else:
        out.append("no cycle between rooms")
    return "\n".join(out) + "\n"


def draw_png(g: Graph, path: Path, title: str = "import graph") -> None:
    """Draw the graph in layers (lowest layer at the bottom) with matplotlib; write a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import FancyArrowPatch

    lay = layers(g)
    rows: dict[int, list[str]] = {}
    for v, k in lay.items():
        rows.setdefault(k, []).append(v)
    width = max(len(r) for r in rows.values())
    pos: dict[str, tuple[float, float]] = {}

    def place() -> None:
        for k, row in rows.items():
            for i, v in enumerate(row):
                pos[v] = ((i + 0.5) * width / len(row), float(k))

    # each row by package (the two packages stay apart), then by name; then a few barycenter
    # sweeps (each room under the mean position of its neighbours) to uncross the arrows
    for k in rows:
        rows[k].sort(key=lambda v: (v.split(".")[0] != PACKAGES[0], v))
    place()
    nbrs: dict[str, set[str]] = {v: set(g.edges.get(v, ())) for v in g.nodes}
    for a, bs in g.edges.items():
        for b in bs:
            nbrs[b].add(a)
    for _ in range(4):
        for k in sorted(rows, reverse=True) + sorted(rows):
            bary = {v: sum(pos[w][0] for w in nbrs[v]) / len(nbrs[v]) if nbrs[v] else pos[v][0] for v in rows[k]}
            rows[k].sort(key=lambda v: (v.split(".")[0] != PACKAGES[0], bary[v]))
            place()
    cyc = {v for c in cycles(g) for v in c}
    fig, ax = plt.subplots(figsize=(max(8.0, 1.7 * width), 1.3 * (max(rows) + 1) + 0.8))
    for a in g.edges:
        for b in g.edges[a]:
            bad = a in cyc and b in cyc
            ax.add_patch(
                FancyArrowPatch(
                    pos[a],
                    pos[b],
                    arrowstyle="-|>",
                    mutation_scale=9,
                    color="tab:red" if bad else "0.55",
                    lw=1.4 if bad else 0.7,
                    shrinkA=14,
                    shrinkB=14,
                    connectionstyle="arc3,rad=0.08",
                    zorder=1,
                )
            )
    for v, (x, y) in pos.items():
        fw = v.startswith("firmware_model")
        ax.text(
            x,
            y,
            _label(v).replace("fcsitl/", "").replace("firmware_model/", "fw/"),
            ha="center",
            va="center",
            fontsize=8,
            zorder=2,
            bbox={
                "boxstyle": "round,pad=0.3",
                "fc": "#fde9c8" if fw else "#dbe9f6",
                "ec": "tab:red" if v in cyc else "0.3",
            },
        )
    ax.set_xlim(-0.2, width + 0.2)
    ax.set_ylim(-0.6, max(rows) + 0.6)
    ax.axis("off")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


DOC = ROOT / "docs" / "architecture.md"
FIGURE = ROOT / "docs" / "figures" / "import_graph.png"
BEGIN = "<!-- import-graph: generated by tools/import_graph.py --write-docs; do not edit -->"
END = "<!-- /import-graph -->"


def docs_block(g: Graph) -> str:
    """The generated part of docs/architecture.md: the reduced graph as mermaid, and the cycles."""
    cyc = cycles(g)
    status = "no cycle between rooms" if not cyc else "; ".join("CYCLE " + " <-> ".join(map(_label, c)) for c in cyc)
    return f"{BEGIN}\n```mermaid\n{mermaid(reduced(g))}```\n\n{status}.\n{END}"


def write_docs(g: Graph, doc: Path = DOC, figure: Path = FIGURE) -> None:
    """Replace the generated block of ``doc`` and redraw ``figure`` (transitive reduction)."""
    text = doc.read_text(encoding="utf-8")
    i, j = text.find(BEGIN), text.find(END)
    if i < 0 or j < i:
        raise SystemExit(f"import_graph: error: {doc} has no generated block ({BEGIN} ... {END})")
    doc.write_text(text[:i] + docs_block(g) + text[j + len(END) :], encoding="utf-8")
    draw_png(reduced(g), figure, "import graph between rooms, transitive reduction (arrow: importer -> imported)")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description="Folder-level import graph of the project and its cycles (read with ast).",
        epilog="examples:\n  python tools/import_graph.py --check\n"
        "  python tools/import_graph.py --png docs/figures/import_graph.png --mermaid",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--package", action="append", help="package to read (default: fcsitl and firmware_model)")
    p.add_argument("--level", choices=("folder", "module"), default="folder", help="rooms: folders or modules")
    p.add_argument("--check", action="store_true", help="exit 1 when there is a cycle (or, with --private, a use)")
    p.add_argument("--private", action="store_true", help="list _private names used across modules")
    p.add_argument("--mermaid", action="store_true", help="print a mermaid flowchart")
    p.add_argument("--png", metavar="PATH", help="draw the graph into a PNG")
    p.add_argument("--json", action="store_true", help="print nodes, edges and cycles as JSON")
    p.add_argument("--write-docs", action="store_true", help="regenerate the graph in docs/architecture.md and its PNG")
    p.add_argument(
        "--reduce",
        action="store_true",
        help="drop the edges implied by others (transitive reduction) in --png/--mermaid",
    )
    args = p.parse_args(argv)
    pkgs = tuple(args.package or PACKAGES)
    for pkg in pkgs:
        if not (ROOT / pkg / "__init__.py").is_file():
            print(f"import_graph: error: --package {pkg}: no package {pkg}/ in the project", file=sys.stderr)
            return 2
    if args.private:
        uses = private_uses(ROOT, pkgs)
        for u in uses:
            print(u)
        print(f"{len(uses)} _private name(s) used across modules" if uses else "no _private name used across modules")
        return 1 if args.check and uses else 0
    g = build_graph(ROOT, pkgs, args.level)
    cyc = cycles(g)
    if args.json:
        doc = {
            "packages": list(pkgs),
            "level": args.level,
            "nodes": sorted(g.nodes),
            "edges": {a: sorted(b) for a, b in sorted(g.edges.items())},
            "cycles": cyc,
        }
        print(json.dumps(doc, indent=1))
    elif args.mermaid:
        print(mermaid(reduced(g) if args.reduce else g), end="")
    elif not args.png and not args.write_docs:
        print(text(g), end="")
    if args.write_docs:
        write_docs(g)
    if args.png:
        title = "import graph, transitive reduction" if args.reduce else "import graph"
        title += " (arrow: importer -> imported; fw = firmware_model; red: cycle)"
        draw_png(reduced(g) if args.reduce else g, Path(args.png), title)
    missing = unresolved_imports(ROOT, pkgs) if args.check else []
    for m in missing:
        print(f"import_graph: no such module: {m}", file=sys.stderr)
    if args.check and cyc:
        if args.json or args.mermaid or args.png:
            print(text(g), end="", file=sys.stderr)
        return 1
    return 1 if missing else 0


if __name__ == "__main__":
    sys.exit(main())
