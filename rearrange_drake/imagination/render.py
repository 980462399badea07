"""Renders layouts with the scene's own camera model, so that perception reads an imagined
scene exactly as it reads the real one (colour, depth and labels, all registered)."""

from collections import Counter

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from rearrange_drake.models import TABLE_HEIGHT, load_catalogue
from rearrange_drake.scenario import CameraSpec, ObjectSpec, Scenario

PARKED_Z = -2.0  # objects not in a layout wait here, under the table and beyond the far plane


class LayoutRenderer:
    """One render diagram holding enough instances of every class; a layout moves them."""

    def __init__(self, counts: Counter, camera: CameraSpec | None = None):
        from rearrange_drake.station import make_station
        catalogue = load_catalogue()
        specs = []
        for label, n in sorted(counts.items()):
            for k in range(n):
                specs.append(ObjectSpec(label=label, xy=[0.0, 0.0], yaw_deg=0.0,
                                        name=f"{catalogue[label].model_name}_{k}"))
        self.instances = {label: [s.name for s in specs if s.label == label] for label in counts}
        self.station = make_station(Scenario(name="imagination", robots=[], objects=specs,
                                             camera=camera or CameraSpec()))
        self.context = self.station.diagram.CreateDefaultContext()
        self.plant_context = self.station.plant.GetMyContextFromRoot(self.context)
        self.camera = self.station.camera_model()

    def render(self, slots) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rgb (H, W, 3) uint8, depth (H, W) m, labels (H, W)) of the slots' layout.

        Raises ValueError when a layout needs more instances of a class than were built."""
        used: dict[str, int] = {}
        plant = self.station.plant
        for slot in slots:
            k = used.get(slot.label, 0)
            names = self.instances.get(slot.label, [])
            if k >= len(names):
                raise ValueError(f"renderer holds {len(names)} {slot.label}(s), layout needs more")
            used[slot.label] = k + 1
            X = RigidTransform(RollPitchYaw(0, 0, slot.yaw),
                               [slot.xy[0], slot.xy[1], TABLE_HEIGHT])
            plant.SetFreeBodyPose(self.plant_context, self.station.object_body(names[k]), X)
        for label, names in self.instances.items():
            for name in names[used.get(label, 0):]:
                plant.SetFreeBodyPose(self.plant_context, self.station.object_body(name),
                                      RigidTransform([0.0, 0.0, PARKED_Z]))
        port = lambda n: np.array(self.station.diagram.GetOutputPort(n).Eval(self.context).data)
        return (port("camera.color_image")[..., :3].copy(), port("camera.depth_image")[..., 0].copy(),
                port("camera.label_image")[..., 0].copy())


def write_background(path) -> None:
    """The empty table, seen by the default camera: the shipped inpainting background."""
    import cv2
    rgb, _, _ = LayoutRenderer(Counter()).render([])
    cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))


if __name__ == "__main__":
    from rearrange_drake.imagination.inpaint import DEFAULT_BACKGROUNDS
    DEFAULT_BACKGROUNDS.mkdir(parents=True, exist_ok=True)
    write_background(DEFAULT_BACKGROUNDS / "table.png")
