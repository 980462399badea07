"""Renders catalogue objects with the scene's own camera (a station without arms), so that
perception reads an imagined scene exactly as it reads the real one:

- LayoutRenderer: the procedural imaginer's renderer (colour, depth and labels, registered);
  rearrangement.add_rearrangement hands it to imagination;
- render_descriptors: each class alone, measured into perception's class descriptors;
- write_background: the empty table, the shipped inpainting background.

    python -m rearrange_drake.rendering descriptors   # rewrite perception/data/descriptors.json
    python -m rearrange_drake.rendering background    # rewrite the inpainting background
"""

import collections
import dataclasses as dc
import json
import sys
from collections import Counter
from pathlib import Path

import cv2
import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from rearrange_drake.imagination.inpaint import DEFAULT_BACKGROUNDS
from rearrange_drake.models import TABLE_HEIGHT, load_catalogue
from rearrange_drake.perception.descriptors import DESCRIPTORS_FILE, Descriptor, measure
from rearrange_drake.perception.table import find_table
from rearrange_drake.scenario import CameraSpec, ObjectSpec, Scenario
from rearrange_drake.station import make_station

PARKED_Z = -2.0  # objects not in a layout wait here, under the table and beyond the far plane
KEPT_RENDERERS = 2  # cameras whose layout renderer a process keeps (layout_renderer)


class LayoutRenderer:
    """One render diagram holding enough instances of every class; a layout moves them."""

    def __init__(self, counts: Counter, camera: CameraSpec | None = None):
        catalogue = load_catalogue()
        specs = []
        for label, n in sorted(counts.items()):
            for k in range(n):
                specs.append(ObjectSpec(label=label, xy=[0.0, 0.0], yaw_deg=0.0,
                                        name=f"{catalogue[label].model_name}_{k}"))
        self.instances = {label: [s.name for s in specs if s.label == label] for label in counts}
        # Imagined scenes are drawn as the renderer draws them, whatever the camera's noise.
        self.station = make_station(Scenario(name="imagination", robots=[], objects=specs,
                                             camera=(camera or CameraSpec()).noise_free()))
        self.context = self.station.diagram.CreateDefaultContext()
        self.plant_context = self.station.plant.GetMyContextFromRoot(self.context)
        self.camera = self.station.camera_model()

    def render(self, slots, depth: bool = True,
               labels: bool = True) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """(rgb (H, W, 3) uint8, depth (H, W) m, labels (H, W)) of the slots' layout; depth or
        labels False: None in its place, and that image is not rendered (each image is a
        render of its own; imagination reads colour and depth only, and its goal image is
        colour alone).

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
        # Colour first, then depth, then labels: the order every render has been drawn in.
        port = lambda n, channels: np.array(
            self.station.diagram.GetOutputPort(n).Eval(self.context).data[..., channels])
        return (port("camera.color_image", slice(3)),
                port("camera.depth_image", 0) if depth else None,
                port("camera.label_image", 0) if labels else None)


_kept_renderers: collections.OrderedDict = collections.OrderedDict()  # camera (as a tuple)
# -> the LayoutRenderer kept for it, the latest used last


def layout_renderer(counts: Counter, camera: CameraSpec | None = None) -> LayoutRenderer:
    """A LayoutRenderer holding at least `counts` of every class, for the camera, kept per
    process (the KEPT_RENDERERS latest cameras): building one costs 0.2 s, and a batch
    worker's next table asks for one again. Instances a layout does not use wait out of
    sight, so a renderer holding more draws a layout to the same colour and depth pixels
    (its label image numbers the instances otherwise; imagination reads no labels;
    test_imagination: test_a_kept_renderer_draws_what_a_new_one_draws); one too small is
    replaced by one holding the most of each class asked for so far."""
    camera = (camera or CameraSpec()).noise_free()
    key = dc.astuple(camera)
    kept = _kept_renderers.get(key)
    if kept is None or any(len(kept.instances.get(label, ())) < n for label, n in counts.items()):
        held = Counter({label: len(names) for label, names in kept.instances.items()}) \
            if kept else Counter()
        kept = _kept_renderers[key] = LayoutRenderer(held | Counter(counts), camera)
    _kept_renderers.move_to_end(key)
    while len(_kept_renderers) > KEPT_RENDERERS:
        _kept_renderers.popitem(last=False)
    return kept


def write_background(path) -> None:
    """The empty table, seen by the default camera: the shipped inpainting background."""
    rgb, _, _ = LayoutRenderer(Counter()).render([])
    cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))


def render_descriptors() -> dict[str, Descriptor]:
    """Renders every class alone (two yaws, two places each) and measures it."""
    samples: dict[str, list[Descriptor]] = {}
    for label in load_catalogue():
        for xy, yaw in (((0.0, 0.0), 0.0), ((0.25, 0.15), 90.0)):
            scenario = Scenario(name="descriptor", robots=[], camera=CameraSpec().noise_free(),
                                objects=[ObjectSpec(label=label, xy=list(xy), yaw_deg=yaw,
                                                    name="object")])
            station = make_station(scenario)
            context = station.diagram.CreateDefaultContext()
            rgb = np.array(station.diagram.GetOutputPort("camera.color_image").Eval(context).data)
            depth = np.array(station.diagram.GetOutputPort("camera.depth_image").Eval(context).data)
            camera = station.camera_model()
            view = find_table(depth[..., 0], camera)
            points, heights, colours = view.pixels(view.foreground, rgb[..., :3])
            samples.setdefault(label, []).append(measure(points[:, :2], heights, colours, label))
    out = {}
    for label, ds in samples.items():
        hist = np.mean([d.as_array() for d in ds], axis=0)
        out[label] = Descriptor(label, float(np.mean([d.length for d in ds])),
                                float(np.mean([d.width for d in ds])),
                                float(np.mean([d.height for d in ds])), hist.tolist())
    return out


def write_descriptors(path=DESCRIPTORS_FILE) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = {"note": "written by python -m rearrange_drake.rendering descriptors",
            "classes": {k: dc.asdict(v) for k, v in render_descriptors().items()}}
    path.write_text(json.dumps(data, indent=1) + "\n")


def main(argv) -> int:
    if argv == ["descriptors"]:
        write_descriptors()
    elif argv == ["background"]:
        DEFAULT_BACKGROUNDS.mkdir(parents=True, exist_ok=True)
        write_background(DEFAULT_BACKGROUNDS / "table.png")
    else:
        print("usage: python -m rearrange_drake.rendering descriptors|background", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
