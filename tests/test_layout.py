"""The layout's rules, checked on the source: imports run one way (tracking/ <- drivers/ <-
app/; real drivers never import the simulator), and every error is in the one tree
(tracking/errors.py draws it)."""

import ast
import importlib
import inspect
import pkgutil
from pathlib import Path

import pytest

import app
import drivers
import tracking
from tracking.errors import OmniteleopError

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("app", "drivers", "tracking")


def _module_name(path: Path, root: Path) -> str:
    rel = path.relative_to(root).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path, root: Path) -> list[tuple[int, str]]:
    """(line, module) of every import in a file, relative ones resolved, those inside
    functions and TYPE_CHECKING blocks included."""
    tree = ast.parse(path.read_text(), str(path))
    package = _module_name(path, root).split(".")
    if path.name != "__init__.py":
        package = package[:-1]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.append((node.lineno, mod))
    return out


def _violation(top: tuple[str, ...], module: str) -> str | None:
    room, root = top[0], module.split(".")[0]
    if room == "tracking" and root in ("app", "drivers"):
        return "tracking/ imports nothing of ours outside tracking/"
    if room == "drivers" and root == "app":
        return "drivers/ imports tracking/ only"
    if room == "drivers" and top[1] != "sim" and module.startswith("drivers.sim"):
        return "real drivers import nothing of drivers/sim"
    return None


def violations(root: Path = ROOT) -> list[str]:
    found = []
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            for line, module in _imports(path, root):
                why = _violation(path.relative_to(root).parts, module)
                if why:
                    found.append(f"{path.relative_to(root)}:{line} imports {module}: {why}")
    return found


def test_imports_run_one_way():
    assert violations() == []


def test_the_rule_catches_what_it_is_for(tmp_path):
    """The check itself: a tracking module importing the drivers, a real driver importing
    the simulator (relative imports too) are found; the simulator importing a real
    driver's codec, and the app importing anything, are not."""
    files = {
        "tracking/bad.py": "from drivers.base import STOP\n",
        "tracking/pose/bad_relative.py": "def f():\n    from ...app import cli\n",
        "drivers/can/bad.py": "from drivers.sim.world import World\n",
        "drivers/sim/good.py": "from drivers.can.agilex import AgilexProfile\n",
        "app/good.py": "import drivers.sim\nfrom tracking import frames\n",
    }
    for name, text in files.items():
        p = tmp_path / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    found = violations(tmp_path)
    assert len(found) == 3, found
    assert any("tracking/bad.py:1 imports drivers.base" in f for f in found)
    assert any("bad_relative.py:2 imports app" in f for f in found)
    assert any("drivers/can/bad.py:1 imports drivers.sim.world" in f for f in found)


def _our_exceptions() -> list[type]:
    classes = {}
    for pkg in (app, drivers, tracking):
        for info in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
            if info.name.endswith("__main__"):
                continue
            module = importlib.import_module(info.name)
            for _, obj in inspect.getmembers(module, inspect.isclass):
                if issubclass(obj, BaseException) and obj.__module__ == module.__name__:
                    classes[obj.__qualname__] = obj
    return list(classes.values())


def test_every_error_is_in_the_one_tree_and_drawn():
    drawing = importlib.import_module("tracking.errors").__doc__
    found = _our_exceptions()
    assert len(found) >= 20, [c.__name__ for c in found]
    for cls in found:
        assert issubclass(cls, OmniteleopError), f"{cls.__module__}.{cls.__name__}"
        assert f"+-- {cls.__name__}" in drawing or cls is OmniteleopError, cls.__name__


@pytest.mark.parametrize("name", ["drivers.can", "drivers.mavlink", "drivers.sim.vehicle"])
def test_the_registry_names_modules_that_load(name):
    from drivers.registry import BUILTIN_SCHEMES

    assert any(target.startswith(name + ":") for target in BUILTIN_SCHEMES.values())
    importlib.import_module(name)
