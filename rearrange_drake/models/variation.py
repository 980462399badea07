"""One object's model as the uncertain world has it: heavier or lighter, its centre of mass
elsewhere, a few per cent larger or smaller, more or less slippery. Applied to the SDF text of
a catalogue model, which the robot's own models keep nominal (scenario key `world`)."""

import dataclasses as dc
import xml.etree.ElementTree as ET

import numpy as np

DRAKE_NS = "http://drake.mit.edu"
ET.register_namespace("drake", DRAKE_NS)
INERTIA_KEYS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


@dc.dataclass(frozen=True)
class ObjectVariation:
    mass_factor: float = 1.0
    com_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m, in the object frame
    size_factor: float = 1.0  # every length of the model, about its frame's origin
    friction: float | None = None  # static and dynamic mu of every collision shape; None: keep

    @property
    def nominal(self) -> bool:
        return self == ObjectVariation()


def _numbers(element) -> list[float]:
    return [float(v) for v in element.text.split()]


def _set_numbers(element, values) -> None:
    element.text = " ".join(f"{v:.9g}" for v in values)


def vary_sdf(text: str, variation: ObjectVariation) -> str:
    """The SDF model text with the variation applied (the text itself when nominal). Sizes
    scale every pose's translation and every box size, cylinder radius and length, sphere
    radius and ellipsoid radii, so the object still rests on its frame's z = 0; the inertia
    scales with the mass and the square of the size."""
    if variation.nominal:
        return text
    root = ET.fromstring(text)
    s, k = variation.size_factor, variation.mass_factor
    for pose in root.iter("pose"):
        values = _numbers(pose)
        _set_numbers(pose, [v * s for v in values[:3]] + values[3:])
    for tag in ("size", "radius", "length", "radii"):
        for element in root.iter(tag):
            _set_numbers(element, [v * s for v in _numbers(element)])
    for inertial in root.iter("inertial"):
        mass = inertial.find("mass")
        _set_numbers(mass, [_numbers(mass)[0] * k])
        for key in INERTIA_KEYS:
            element = inertial.find(f"inertia/{key}")
            _set_numbers(element, [_numbers(element)[0] * k * s * s])
        pose = inertial.find("pose")
        values = _numbers(pose)
        _set_numbers(pose, list(np.add(values[:3], variation.com_offset)) + values[3:])
    if variation.friction is not None:
        for name in ("mu_dynamic", "mu_static"):
            for element in root.iter(f"{{{DRAKE_NS}}}{name}"):
                _set_numbers(element, [variation.friction])
    return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode")


def draw_variation(world, rng: np.random.Generator) -> ObjectVariation:
    """One object's variation under a scenario's `world` section (WorldSpec)."""
    u = lambda half: float(rng.uniform(-half, half)) if half > 0 else 0.0
    offset = (u(world.com_offset), u(world.com_offset), u(world.com_offset / 2))
    friction = float(rng.uniform(*world.friction)) if world.friction else None
    return ObjectVariation(1.0 + u(world.mass_scale), offset, 1.0 + u(world.size_scale),
                           friction)
