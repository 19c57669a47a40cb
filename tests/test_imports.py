"""The package's import graph (static, lazy imports included): no cycles, and the lower layers
(``envs``, ``models``, ``deploy``) import nothing above them."""

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "mrta"
UPPER = ("mrta.train", "mrta.eval", "mrta.curriculum", "mrta.collectors")
LOWER = ("mrta.envs", "mrta.models", "mrta.deploy")


def graph() -> dict[str, set[str]]:
    mods = {}
    for path in PKG.rglob("*.py"):
        name = ".".join(path.relative_to(PKG.parent).with_suffix("").parts)
        mods[name.removesuffix(".__init__")] = path
    edges: dict[str, set[str]] = {m: set() for m in mods}
    for m, path in mods.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                targets = [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
            else:
                continue
            for t in targets:
                while t and t not in mods:
                    t = t.rpartition(".")[0]
                if t and t != m and not t.startswith(m + ".") and not m.startswith(t + "."):
                    edges[m].add(t)  # a package and its own modules may import each other
    return edges


def test_no_import_cycles():
    edges, state, cycles = graph(), {}, []

    def visit(u, path):
        state[u] = "open"
        for v in sorted(edges[u]):
            if state.get(v) == "open":
                cycles.append(path[path.index(v):] + [v])
            elif v not in state:
                visit(v, [*path, v])
        state[u] = "done"

    for m in sorted(edges):
        if m not in state:
            visit(m, [m])
    assert not cycles, [" -> ".join(c) for c in cycles]


def test_lower_layers_import_nothing_above_them():
    up = {m: sorted(t for t in ts if t.startswith(UPPER)) for m, ts in graph().items() if m.startswith(LOWER)}
    assert not {m: ts for m, ts in up.items() if ts}
