"""The package's layering (shared/DESIGN.md), held by walking every import of every module,
those inside functions included: hidden imports are how the layers slipped before."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "rearrange_drake"

GROUND = {"scene", "geometry", "timing", "robots", "models", "sensor_noise"}
ALGORITHMS = {"perception", "imagination", "lfd", "motion", "planning", "execution"}
# What each room may import of the package besides itself (rooms: a top-level module, or a
# subpackage). Rooms not listed (run, report, rendering, rearrangement, bench, batch, cli,
# __main__) sit above everything listed here.
ALLOWED = {
    "scene": set(),
    "geometry": set(),
    "timing": set(),
    "robots": set(),
    "models": set(),
    "sensor_noise": set(),
    "scenario": {"models", "robots", "geometry", "scene", "sensor_noise"},
    "station": {"scenario", "models", "robots", "scene", "geometry", "sensor_noise"},
    "perception": GROUND,
    "imagination": GROUND,
    "lfd": GROUND,
    "motion": GROUND | {"lfd"},  # motion asks lfd for paths
    "planning": GROUND | {"motion"},  # planning asks motion for reach
    "execution": GROUND | {"planning", "motion"},
    "systems": GROUND | ALGORITHMS,
}
# Single modules a room may import beyond its rooms: the station's camera model and the
# camera's own scene graph are systems.
ALLOWED_MODULES = {"station": {"rearrange_drake.systems.sensor",
                               "rearrange_drake.systems.camera_scene"}}
# Imports of the package's own modules inside functions: only where they keep a command's
# start-up short (the CLI builds every benchmark's parser).
LAZY_OK = {"cli", "bench", "batch", "__main__"}


def _room(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def _module_name(path: Path, root: Path = PACKAGE.parent) -> str:
    rel = path.relative_to(root).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path, root: Path = PACKAGE.parent):
    """(imported module, line, inside a function) of every import of the package in the
    module at path (root: the folder holding the package)."""
    tree = ast.parse(path.read_text(), str(path))
    name = _module_name(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    functions = [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef,
                                                              ast.AsyncFunctionDef))]
    inside = {id(n) for f in functions for n in ast.walk(f)} - {id(f) for f in functions}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative
                base = ".".join(package.split(".")[:len(package.split(".")) - node.level + 1]
                                + ([base] if base else []))
            # "from rearrange_drake import bench" imports the submodule bench.
            names = [f"{base}.{a.name}" if base == "rearrange_drake" else base
                     for a in node.names]
        else:
            continue
        for name in names:
            if name == "rearrange_drake" or name.startswith("rearrange_drake."):
                yield name, node.lineno, id(node) in inside


MODULES = sorted(PACKAGE.rglob("*.py"))


def test_every_module_is_walked():
    rooms = {_room(_module_name(p)) for p in MODULES}
    assert {"motion", "execution", "systems", "planning", "station"} <= rooms


@pytest.mark.parametrize("path", MODULES, ids=lambda p: _module_name(p))
def test_imports_follow_the_layers(path):
    room = _room(_module_name(path))
    wrong = []
    for name, line, lazy in _imports(path):
        target = _room(name)
        if target == room:
            pass
        elif room in ALLOWED and target not in ALLOWED[room] and \
                name not in ALLOWED_MODULES.get(room, ()):
            wrong.append(f"line {line}: {room} imports {name}")
        if lazy and room not in LAZY_OK:
            wrong.append(f"line {line}: {name} imported inside a function")
    assert not wrong, "\n".join(wrong)


def test_the_walker_sees_an_import_hidden_in_a_function(tmp_path):
    fake = tmp_path / "rearrange_drake" / "planning" / "fake.py"
    fake.parent.mkdir(parents=True)
    fake.write_text("import numpy\n\ndef f():\n    from ..station import make_station\n"
                    "    from rearrange_drake import bench\n")
    assert list(_imports(fake, tmp_path)) == [("rearrange_drake.station", 4, True),
                                             ("rearrange_drake.bench", 5, True)]
