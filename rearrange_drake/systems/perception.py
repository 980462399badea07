"""PerceptionSystem: captures when asked, segments, latches a SceneObservation.

Inputs: color_image, depth_image, label_image (ground_truth backend only), camera_pose,
capture_request (a counter). Output: observation (SceneObservation), computed from state only,
so a loop through capture_request is not an algebraic loop.

A capture takes `frames` successive camera frames, one per frame_period (the arms are parked
and still meanwhile), fuses them (perception.fusion) and perceives the result; with one frame
it perceives the frame of the update that saw the request.
"""

import dataclasses as dc

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import EventStatus, LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageLabel16I, ImageRgba8U

from rearrange_drake.perception.fusion import fuse
from rearrange_drake.perception.observe import observe
from rearrange_drake.perception.segmenters import GroundTruthSegmenter
from rearrange_drake.perception.table import PerceptionError
from rearrange_drake.scene import CameraModel, SceneObservation, SharedValue
from rearrange_drake.systems import POLL_PERIOD
from rearrange_drake.timing import StageTimer



FRAME_PERIOD = 1 / 30.0  # s between a camera's frames (30 Hz)


def empty_observation(camera: CameraModel) -> SceneObservation:
    return SceneObservation((), 0, 0.0, camera, float("nan"))


@dc.dataclass(frozen=True)
class CaptureInProgress(SharedValue):
    """The frames taken so far for a request (request 0: no capture running)."""
    request: int = 0
    frames: tuple = ()  # ((rgb, depth), ...) copies
    next_time: float = 0.0  # when the next frame is due


class PerceptionSystem(LeafSystem):
    def __init__(self, camera: CameraModel, segmenter, period: float = POLL_PERIOD,
                 timer: StageTimer | None = None, frames: int = 1,
                 frame_period: float = FRAME_PERIOD):
        super().__init__()
        self._timer = timer or StageTimer()
        self._camera = camera
        self._segmenter = segmenter
        self._frames, self._frame_period = frames, frame_period
        self._needs_labels = isinstance(segmenter, GroundTruthSegmenter)
        self.DeclareAbstractInputPort("color_image", AbstractValue.Make(ImageRgba8U()))
        self.DeclareAbstractInputPort("depth_image", AbstractValue.Make(ImageDepth32F()))
        self.DeclareAbstractInputPort("label_image", AbstractValue.Make(ImageLabel16I()))
        self.DeclareAbstractInputPort("camera_pose", AbstractValue.Make(RigidTransform()))
        self._request = self.DeclareVectorInputPort("capture_request", 1)
        self._observation = self.DeclareAbstractState(
            AbstractValue.Make(empty_observation(camera)))
        self._served = self.DeclareDiscreteState(1)  # the last request counter served
        self._progress = self.DeclareAbstractState(AbstractValue.Make(CaptureInProgress()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._maybe_capture)
        self.DeclareAbstractOutputPort(
            "observation", lambda: AbstractValue.Make(empty_observation(camera)),
            self._output, prerequisites_of_calc={self.abstract_state_ticket(self._observation)})

    def _maybe_capture(self, context, state) -> EventStatus:
        progress = context.get_abstract_state(self._progress).get_value()
        t = context.get_time()
        if not progress.request:
            request = self._request.Eval(context)[0]
            if request <= context.get_discrete_state(self._served).GetAtIndex(0):
                return EventStatus.DidNothing()  # (systems: POLL_PERIOD)
            progress = CaptureInProgress(int(request), (), t)
        if t + 1e-9 < progress.next_time:
            return EventStatus.DidNothing()
        with self._timer.stage("perception"):
            frames = progress.frames + (self._frame(context, copy=self._frames > 1),)
            if len(frames) < self._frames:
                progress = CaptureInProgress(progress.request, frames, t + self._frame_period)
            else:
                obs = self._perceive(context, fuse(frames), progress.request)
                state.get_mutable_abstract_state(self._observation).set_value(obs)
                state.get_mutable_discrete_state(self._served).SetAtIndex(0, progress.request)
                progress = CaptureInProgress()
        state.get_mutable_abstract_state(self._progress).set_value(progress)
        return EventStatus.Succeeded()

    def capture(self, context, capture_id: int) -> SceneObservation:
        """Renders (by evaluating the image inputs) and perceives one frame now."""
        return self._perceive(context, self._frame(context), capture_id)

    def _frame(self, context, copy: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """(rgb, depth) the camera reports now (copies, to keep beside later frames)."""
        rgb = np.array(self.GetInputPort("color_image").Eval(context).data, copy=copy)
        depth = np.array(self.GetInputPort("depth_image").Eval(context).data, copy=copy)
        return rgb, depth[..., 0]

    def _perceive(self, context, frame, capture_id: int) -> SceneObservation:
        X_WC = self.GetInputPort("camera_pose").Eval(context)
        camera = dc.replace(self._camera, X_WC=X_WC.GetAsMatrix4())
        rgb, depth = frame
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
