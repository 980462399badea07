"""PerceptionSystem: captures a frame when asked, segments it, latches a SceneObservation.

Inputs: color_image, depth_image, label_image (ground_truth backend only), camera_pose,
capture_request (a counter). Output: observation (SceneObservation), computed from state only,
so a loop through capture_request is not an algebraic loop.
"""

import dataclasses as dc

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageLabel16I, ImageRgba8U

from rearrange_drake.perception.observe import observe
from rearrange_drake.perception.segmenters import GroundTruthSegmenter
from rearrange_drake.perception.table import PerceptionError
from rearrange_drake.scene import CameraModel, SceneObservation
from rearrange_drake.systems import POLL_PERIOD
from rearrange_drake.timing import StageTimer



def empty_observation(camera: CameraModel) -> SceneObservation:
    return SceneObservation((), 0, 0.0, camera, float("nan"))


class PerceptionSystem(LeafSystem):
    def __init__(self, camera: CameraModel, segmenter, period: float = POLL_PERIOD,
                 timer: StageTimer | None = None):
        super().__init__()
        self._timer = timer or StageTimer()
        self._camera = camera
        self._segmenter = segmenter
        self._needs_labels = isinstance(segmenter, GroundTruthSegmenter)
        self.DeclareAbstractInputPort("color_image", AbstractValue.Make(ImageRgba8U()))
        self.DeclareAbstractInputPort("depth_image", AbstractValue.Make(ImageDepth32F()))
        self.DeclareAbstractInputPort("label_image", AbstractValue.Make(ImageLabel16I()))
        self.DeclareAbstractInputPort("camera_pose", AbstractValue.Make(RigidTransform()))
        self._request = self.DeclareVectorInputPort("capture_request", 1)
        self._observation = self.DeclareAbstractState(
            AbstractValue.Make(empty_observation(camera)))
        self._served = self.DeclareDiscreteState(1)  # the last request counter served
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._maybe_capture)
        self.DeclareAbstractOutputPort(
            "observation", lambda: AbstractValue.Make(empty_observation(camera)),
            self._output, prerequisites_of_calc={self.abstract_state_ticket(self._observation)})

    def _maybe_capture(self, context, state) -> None:
        request = self._request.Eval(context)[0]
        if request <= context.get_discrete_state(self._served).GetAtIndex(0):
            return
        with self._timer.stage("perception"):
            obs = self.capture(context, int(request))
        state.get_mutable_abstract_state(self._observation).set_value(obs)
        state.get_mutable_discrete_state(self._served).SetAtIndex(0, request)

    def capture(self, context, capture_id: int) -> SceneObservation:
        """Renders (by evaluating the image inputs) and perceives one frame now."""
        X_WC = self.GetInputPort("camera_pose").Eval(context)
        camera = dc.replace(self._camera, X_WC=X_WC.GetAsMatrix4())
        rgb = np.array(self.GetInputPort("color_image").Eval(context).data, copy=False)
        depth = np.array(self.GetInputPort("depth_image").Eval(context).data, copy=False)
        labels = None
        if self._needs_labels:
            labels = np.array(self.GetInputPort("label_image").Eval(context).data, copy=False)
        try:
            return observe(rgb, depth, camera, self._segmenter, labels, capture_id,
                           context.get_time())
        except PerceptionError as e:
            return SceneObservation((), capture_id, context.get_time(), camera, float("nan"),
                                    np.array(rgb[..., :3]), str(e))

    def _output(self, context, output) -> None:
        output.set_value(context.get_abstract_state(self._observation).get_value())
