"""The code layout that docs/layout.md describes holds: every module is on the page, every name
the page gives exists, data flows one way (reference/ never imports compare/), and no module in
compare/ reaches into another module's private names."""
import ast
import importlib
import re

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


def test_reference_never_imports_compare():
    for p in _modules("reference"):
        for mod, _, level in _imports(p):
            assert level > 0 or not mod.startswith("compare"), f"{p.relative_to(ROOT)} imports {mod}"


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
