"""The camera's own SceneGraph: a copy of the plant's perception geometry, posed from the
plant's body poses only when the camera renders.

A SceneGraph hands every pose update to each of its render engines, and the plant's
SceneGraph updates poses at every step (contact needs them), so a renderer there costs a
pose upload per step although the camera renders only at captures (about 7 % of a run's wall
time in perf). Here the renderer lives in a second SceneGraph whose pose input is pulled,
through `CameraScenePoses`, only when a camera port is evaluated; the images are the same
(test_systems: test_the_camera_scene_renders_what_the_plant_holds).
"""

from pydrake.common.value import AbstractValue
from pydrake.geometry import (FramePoseVector, GeometryFrame, GeometryInstance,
                              PerceptionProperties, Role, SceneGraph)
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem


def add_camera_scene(builder, plant, scene_graph: SceneGraph) -> SceneGraph:
    """Adds a SceneGraph holding every perception-role geometry of the plant's `scene_graph`
    (same shapes, poses in their bodies and perception properties, hence the same render
    labels) and a `CameraScenePoses` that poses its frames from the plant's body poses.
    Call after plant.Finalize(); returns the new SceneGraph (add the renderer to it)."""
    inspector = scene_graph.model_inspector()
    camera_scene = builder.AddSystem(SceneGraph())
    camera_scene.set_name("camera_scene_graph")
    source = camera_scene.RegisterSource("plant_perception_copy")
    frames = {}  # body index -> the camera scene's frame for it
    for geometry in inspector.GetAllGeometryIds(Role.kPerception):
        body = plant.GetBodyFromFrameId(inspector.GetFrameId(geometry))
        copy = GeometryInstance(inspector.GetPoseInFrame(geometry),
                                inspector.GetShape(geometry), inspector.GetName(geometry))
        copy.set_perception_properties(
            PerceptionProperties(inspector.GetPerceptionProperties(geometry)))
        if body is None or body.index() == plant.world_body().index():
            camera_scene.RegisterAnchoredGeometry(source, copy)
            continue
        if body.index() not in frames:
            frames[body.index()] = camera_scene.RegisterFrame(
                source, GeometryFrame(f"{plant.GetModelInstanceName(body.model_instance())}"
                                      f"::{body.name()}"))
        camera_scene.RegisterGeometry(source, frames[body.index()], copy)
    poses = builder.AddSystem(CameraScenePoses(frames))
    poses.set_name("camera_scene_poses")
    builder.Connect(plant.get_body_poses_output_port(), poses.get_input_port())
    builder.Connect(poses.get_output_port(), camera_scene.get_source_pose_port(source))
    return camera_scene


class CameraScenePoses(LeafSystem):
    """Body poses (the plant's body_poses) -> the camera scene's FramePoseVector."""

    def __init__(self, frames: dict):
        super().__init__()
        self._frames = [(int(index), frame) for index, frame in frames.items()]
        self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self.DeclareAbstractOutputPort("geometry_pose",
                                       lambda: AbstractValue.Make(FramePoseVector()),
                                       self._calc)

    def _calc(self, context, output) -> None:
        X_WB = self.get_input_port().Eval(context)
        poses = output.get_mutable_value()
        poses.clear()
        for index, frame in self._frames:
            poses.set_value(frame, X_WB[index])
