"""The code layout that docs/layout.md describes holds: every module is on the page, every name
the page gives exists, data flows one way (reference/ never imports compare/), and no module in
compare/ reaches into another module's private names."""
import ast
import importlib
import re
import sys

import pytest

from tests.conftest import ROOT

PAGE = (ROOT / "docs" / "layout.md").read_text()


def _modules(folder):
    return sorted(p for p in (ROOT / folder).rglob("*.py") if p.name != "__init__.py")


def test_every_module_is_on_the_layout_page():
    for p in _modules("reference"):
        assert f"`{p.stem}`" in PAGE, f"reference/{p.name} is not described in docs/layout.md"
    for p in _modules("compare"):
        assert f"`{p.stem}`" in PAGE or f"`{p.name}`" in PAGE, f"{p.relative_to(ROOT)} is not in docs/layout.md"


def test_every_dotted_name_on_the_page_exists():
    for dotted in sorted(set(re.findall(r"`((?:reference|compare)\.[\w.]+)`", PAGE))):
        parts = dotted.split(".")
        for cut in range(len(parts), 0, -1):
            try:
                obj = importlib.import_module(".".join(parts[:cut]))
                break
            except ModuleNotFoundError:
                continue
        for attr in parts[cut:]:
            assert hasattr(obj, attr), f"docs/layout.md names {dotted}, which does not exist"
            obj = getattr(obj, attr)


def _imports(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            yield node.module or "", [a.name for a in node.names], node.level
        elif isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, [], 0


#: The one place the product reaches into kbref.compare: the commands that run a study or its plots
#: (``kbref compare``, ``kbref residuals``), inside the functions that run them.
PRODUCT_TO_COMPARE = {("reference/cli.py", "cmd_compare"), ("reference/cli.py", "cmd_residuals")}


def _module_name(path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    parts[0] = {"reference": "kbref", "compare": "kbref.compare"}[parts[0]]
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _all_modules():
    return {_module_name(p): p for folder in ("reference", "compare") for p in (ROOT / folder).rglob("*.py")}


def _absolute(current: str, path, module: str, level: int) -> str:
    if not level:
        return module
    base = current.split(".")
    if path.name != "__init__.py":
        base = base[:-1]
    base = base[:len(base) - level + 1]
    return ".".join(base + ([module] if module else []))


def _import_graph():
    """kbref module → the kbref modules it imports, anywhere in it (functions included)."""
    mods = _all_modules()
    graph = {}
    for name, path in mods.items():
        deps = set()
        for mod, names, level in _imports(path):
            full = _absolute(name, path, mod, level)
            for target in [f"{full}.{n}" for n in names] + [full]:
                while target and target not in mods:
                    target = target.rpartition(".")[0]
                if target and target != name and not name.startswith(target + "."):
                    deps.add(target)
        graph[name] = deps
    return graph


def test_one_import_name():
    # the repository's folders are the package kbref (pyproject.toml): nothing imports them by folder name
    for path in sorted(ROOT.glob("*/**/*.py")):
        if ".venv" in path.parts[len(ROOT.parts):][0] or path.parts[len(ROOT.parts)] in ("build", "results"):
            continue
        for mod, _, level in _imports(path):
            assert level > 0 or mod.split(".")[0] not in ("reference", "compare"), \
                f"{path.relative_to(ROOT)} imports {mod}: import kbref (or kbref.compare) instead"


def test_reference_never_imports_compare():
    for p in _modules("reference"):
        tree = ast.parse(p.read_text())
        for fn in [None] + [n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)]:
            body = tree.body if fn is None else fn.body
            for node in (n for stmt in body for n in ast.walk(stmt)) if fn else body:
                if not isinstance(node, (ast.Import, ast.ImportFrom)):
                    continue
                mods = [node.module or ""] if isinstance(node, ast.ImportFrom) else [a.name for a in node.names]
                for mod in mods:
                    if mod.startswith("kbref.compare") and (fn is None or
                                                            (str(p.relative_to(ROOT)), fn.name) not in PRODUCT_TO_COMPARE):
                        raise AssertionError(f"{p.relative_to(ROOT)}"
                                             f"{'' if fn is None else ':' + fn.name} imports {mod}")


def test_no_import_cycles():
    graph = _import_graph()
    index, low, stack, on, cycles, counter = {}, {}, [], set(), [], [0]

    def visit(v):                                           # Tarjan's strongly connected components
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))
    for v in graph:
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"


def test_the_cycle_check_sees_a_cycle(monkeypatch):
    # the check above is not vacuous: a graph with a cycle in it is reported
    real = _import_graph()
    assert "kbref.compute" in real["kbref.solver"] and "kbref.forward" in real["kbref.compute"]
    with pytest.raises(AssertionError, match="import cycles"):
        monkeypatch.setattr(sys.modules[__name__], "_import_graph",
                            lambda: {**real, "kbref.forward": real["kbref.forward"] | {"kbref.solver"}})
        test_no_import_cycles()


def test_no_experiment_imports_another():
    # the paper's experiments and the studies share code through compare/common and the adapters only
    graph = _import_graph()
    kinds = ("kbref.compare.paper.", "kbref.compare.studies.")
    for name, deps in graph.items():
        if name.startswith(kinds):
            bad = sorted(d for d in deps if d.startswith(kinds))
            assert not bad, f"{name} imports the experiment(s) {bad}: move what they share to compare/common"


def test_one_place_chooses_the_engine():
    # kbref.compute decides; the reference's modules know no engine, and nothing writes the environment
    graph = _import_graph()
    for pure in ("kbref.forward", "kbref.backward", "kbref.prediction", "kbref.radial", "kbref.asymmetric",
                 "kbref.centroid", "kbref.models"):
        assert not {"kbref.engine", "kbref.compute"} & graph[pure], f"{pure} imports {graph[pure]}"
    for name, path in _all_modules().items():
        text = path.read_text()
        assert not re.search(r"os\.environ\[[^]]*KBREF|environ\.setdefault\([^)]*KBREF|putenv\(", text), \
            f"{path.relative_to(ROOT)} writes a KBREF_ environment variable"
        if name in ("kbref.compute", "kbref.engine"):
            continue
        assert "KBREF_ENGINE" not in re.sub(r"(?s)\"\"\".*?\"\"\"|#[^\n]*", "", text), \
            f"{path.relative_to(ROOT)} reads KBREF_ENGINE (only kbref.compute does)"
        calls = re.findall(r"\b(?:E|engine)\.(project|backproject|predict|normal|choose|default)\(", text)
        allowed = {"kbref.solver": {"predict", "normal"}}.get(name, set())
        assert set(calls) <= allowed, f"{path.relative_to(ROOT)} calls the engine's {set(calls) - allowed} itself"


@pytest.mark.parametrize("path", _modules("compare"), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_private_name_of_another_module(path):
    tree = ast.parse(path.read_text())
    aliases = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            for a in node.names:
                assert not (a.name.startswith("_") and not a.name.startswith("__")), \
                    f"{path.relative_to(ROOT)} imports the private name {a.name} from {node.module}"
                aliases.add(a.asname or a.name)
        elif isinstance(node, ast.Import):
            aliases.update((a.asname or a.name).split(".")[0] for a in node.names)
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases
                and node.attr.startswith("_") and not node.attr.startswith("__")):
            assert node.value.id in ("np", "os", "sys"), \
                f"{path.relative_to(ROOT)}:{node.lineno} uses the private {node.value.id}.{node.attr}"
