"""The models the package ships, and the catalogue of object classes.

Every model is found through `package.xml` in this folder, registered as the package
`rearrange_drake`, so that `package://rearrange_drake/...` resolves offline.
"""


import dataclasses as dc
import functools
import math
from pathlib import Path

MODELS_DIR = Path(__file__).resolve().parent
PACKAGE_XML = MODELS_DIR / "package.xml"

# The table: a fixed model; its top surface is the plane every object rests on.
TABLE_SIZE = (1.0, 0.7)  # x, y extent of the top (m)
TABLE_HEIGHT = 0.75  # top surface above the floor (m)
TABLE_THICKNESS = 0.04
TABLE_URL = "package://rearrange_drake/table/table.sdf"

SYMMETRIES = ("none", "180", "full")


@dc.dataclass
class Part:
    shape: str = "box"
    size: list[float] = dc.field(default_factory=list)
    xyz: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    yaw: float = 0.0
    rgba: list[float] = dc.field(default_factory=lambda: [0.5, 0.5, 0.5, 1.0])
    role: str = "body"
    collision: bool = True


@dc.dataclass
class Grasp:
    xy: list[float] = dc.field(default_factory=lambda: [0.0, 0.0])
    height: float = 0.01
    width: float = 0.02


@dc.dataclass
class ObjectClass:
    category: str = "other"
    mass: float = 0.1
    symmetry: str = "none"
    has_handle: bool = False
    grasp: Grasp = dc.field(default_factory=Grasp)
    parts: list[Part] = dc.field(default_factory=list)
    collision_shapes: list[Part] = dc.field(default_factory=list)
    name: str = ""

    @property
    def model_name(self) -> str:
        """File stem and model name: COCO names may hold spaces ("cell phone")."""
        return self.name.replace(" ", "_")

    @property
    def url(self) -> str:
        return f"package://rearrange_drake/objects/{self.model_name}.sdf"

    def footprint(self) -> tuple[float, float]:
        """Extent (x, y) of the footprint's bounding box in the object frame (m)."""
        lo, hi = self.bounds()
        return hi[0] - lo[0], hi[1] - lo[1]

    def bounds(self) -> tuple[tuple, tuple]:
        """Corners (lo, hi) of the object's bounding box in its own frame (x, y, z; m), from
        the table (z = 0) up to its top."""
        corners = [c for part in self.parts for c in _part_corners_xy(part)]
        xs, ys = [c[0] for c in corners], [c[1] for c in corners]
        return (min(xs), min(ys), 0.0), (max(xs), max(ys), self.height())

    def height(self) -> float:
        return max(p.xyz[2] + _half_height(p) for p in self.parts)

    def symmetry_period(self) -> float:
        """Yaw period (rad) under which the object looks the same; 0 for full symmetry."""
        return {"none": 2 * math.pi, "180": math.pi, "full": 0.0}[self.symmetry]


def _half_height(part: Part) -> float:
    if part.shape == "box":
        return part.size[2] / 2
    if part.shape == "cylinder":
        return part.size[1] / 2
    return part.size[2]


def _part_corners_xy(part: Part) -> list[tuple[float, float]]:
    if part.shape == "box":
        hx, hy = part.size[0] / 2, part.size[1] / 2
    else:  # cylinder and ellipsoid: bound the round section by its square
        hx = hy = part.size[0]
        if part.shape == "ellipsoid":
            hy = part.size[1]
    c, s = math.cos(part.yaw), math.sin(part.yaw)
    corners = []
    for dx, dy in ((hx, hy), (hx, -hy), (-hx, hy), (-hx, -hy)):
        corners.append((part.xyz[0] + c * dx - s * dy, part.xyz[1] + s * dx + c * dy))
    return corners


@dc.dataclass
class _CatalogueSchema:
    classes: dict[str, ObjectClass] = dc.field(default_factory=dict)


class CatalogueError(ValueError):
    pass


@functools.cache
def load_catalogue(path: str | None = None) -> dict[str, ObjectClass]:
    """Reads the catalogue (default: the one shipped here) into ObjectClass records."""
    from pydrake.common.yaml import yaml_load_typed

    file = Path(path) if path else MODELS_DIR / "catalogue.yaml"

    try:
        text = file.read_text()
        loaded = yaml_load_typed(schema=_CatalogueSchema, data="classes:\n" + _indent(text))
    except (OSError, RuntimeError) as e:
        raise CatalogueError(f"{file}: {e}") from None
    for name, spec in loaded.classes.items():
        spec.name = name
        if spec.symmetry not in SYMMETRIES:
            raise CatalogueError(f"{file}: {name}.symmetry must be one of {SYMMETRIES}")
        if not spec.parts:
            raise CatalogueError(f"{file}: {name} has no parts")
    return loaded.classes


def _indent(text: str) -> str:
    return "".join("  " + line if line.strip() and not line.startswith("#") else line
                   for line in text.splitlines(keepends=True))
