"""The package's import graph, read from the source with ``ast`` (DESIGN.md section 4).

Every import statement counts, inside functions too (a deferred import is still a dependency),
except those under ``if TYPE_CHECKING:``; relative imports are resolved against the package.
"""

from __future__ import annotations

import ast
from pathlib import Path

import mobilemap

SRC = Path(mobilemap.__file__).resolve().parent
# the command line's `simulate` and `demo` run the simulator
SIM_ALLOWED = {"mobilemap.cli", "mobilemap.__main__"}


def _modules() -> dict[str, tuple[Path, bool]]:
    mods = {}
    for f in sorted(SRC.rglob("*.py")):
        parts = list(f.relative_to(SRC.parent).with_suffix("").parts)
        ispkg = parts[-1] == "__init__"
        mods[".".join(parts[:-1] if ispkg else parts)] = (f, ispkg)
    return mods


def _imports(name: str, f: Path, ispkg: bool, mods: dict) -> list[tuple[str, int]]:
    """(imported module of the package, line) for every import statement of one module."""
    tree = ast.parse(f.read_text(encoding="utf-8"), str(f))
    skip: set[int] = set()
    for n in ast.walk(tree):
        if isinstance(n, ast.If) and "TYPE_CHECKING" in ast.dump(n.test):
            skip.update(id(k) for m in n.body for k in ast.walk(m))
    out = []
    for n in ast.walk(tree):
        if id(n) in skip or not isinstance(n, ast.Import | ast.ImportFrom):
            continue
        if isinstance(n, ast.Import):
            targets = [a.name for a in n.names]
        else:
            pkg = name if ispkg else name.rpartition(".")[0]
            for _ in range(max(n.level - 1, 0)):
                pkg = pkg.rpartition(".")[0]
            mod = (pkg + ("." + n.module if n.module else "")) if n.level else (n.module or "")
            targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in mods else mod for a in n.names]
        for t in targets:
            while t and t not in mods and "." in t:
                t = t.rpartition(".")[0]
            if t in mods and t != name:
                out.append((t, n.lineno))
    return out


def _graph() -> dict[str, list[tuple[str, int]]]:
    mods = _modules()
    return {name: _imports(name, f, ispkg, mods) for name, (f, ispkg) in mods.items()}


def _cycle(graph: dict[str, list[tuple[str, int]]]) -> list[str] | None:
    """One import cycle (its modules, the first repeated at the end), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(u: str) -> list[str] | None:
        state[u] = 1
        stack.append(u)
        for v, _ in graph[u]:
            if state.get(v) == 1:
                return stack[stack.index(v) :] + [v]
            if v not in state and (c := visit(v)):
                return c
        state[u] = 2
        stack.pop()
        return None

    for u in sorted(graph):
        if u not in state and (c := visit(u)):
            return c
    return None


def test_cycle_finder_finds_a_cycle() -> None:
    """The finder itself: a loop of three, and none once an edge is gone."""
    g = {"a": [("b", 1)], "b": [("c", 1)], "c": [("a", 1)], "d": [("a", 1)]}
    assert _cycle(g) == ["a", "b", "c", "a"]
    g["c"] = []
    assert _cycle(g) is None


def test_graph_sees_deferred_and_relative_imports() -> None:
    g = _graph()
    assert len(g) > 80
    # a deferred import inside a function (cli -> sim.project for `simulate`)
    assert "mobilemap.sim.project" in {t for t, _ in g["mobilemap.cli"]}


def test_no_import_cycle() -> None:
    g = _graph()
    # cli.py's last lines import the command modules cli_<topic>.py so that they register on
    # its `app` (they import cli for it): that registration edge is not a dependency cycle
    g["mobilemap.cli"] = [
        (t, n) for t, n in g["mobilemap.cli"] if not t.startswith("mobilemap.cli_")
    ]
    cycle = _cycle(g)
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def test_no_sim_import_outside_sim() -> None:
    """Nothing outside sim/ and the CLI imports the simulator (truth files are read via io)."""
    bad = [
        f"{name}:{line} imports {t}"
        for name, edges in _graph().items()
        if not name.startswith("mobilemap.sim") and name not in SIM_ALLOWED
        for t, line in edges
        if t == "mobilemap.sim" or t.startswith("mobilemap.sim.")
    ]
    assert not bad, bad
