"""SensorModel: the station's camera as a real RGB-D camera reports it.

Inputs: color_image (ImageRgba8U), depth_image (ImageDepth32F), as the RgbdSensor renders them.
Outputs: color_image, depth_image (0 where invalid, as drivers report), camera_pose (the pose
the robot believes: the calibrated one, not the true one when the scenario gives the camera an
extrinsic error). Frame k covers times [k, k + 1) / frame_rate: its noise is drawn from
(seed, k) (sensor_noise.apply_noise), so the same time gives the same frame and perception
fusing frames at successive times sees independent noise. A user's own camera driver stands
in for the RgbdSensor and this system together.
"""

import math

from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from rearrange_drake.sensor_noise import (COLOR, DEPTH, SensorNoise, frame_rng, noisy_color,
                                          noisy_depth, run_draws)

FRAME_RATE = 30.0  # Hz, both presets' depth and colour streams


class SensorModel(LeafSystem):
    def __init__(self, noise: SensorNoise, seed: int, fx: float, width: int, height: int,
                 X_WC_believed: RigidTransform, frame_rate: float = FRAME_RATE):
        super().__init__()
        self._noise, self._seed, self._fx, self._rate = noise, seed, fx, frame_rate
        self._gains = run_draws(noise, seed).gains
        self._color = self.DeclareAbstractInputPort("color_image", AbstractValue.Make(
            ImageRgba8U(width, height)))
        self._depth = self.DeclareAbstractInputPort("depth_image", AbstractValue.Make(
            ImageDepth32F(width, height)))
        ticket = {self.time_ticket()}
        self.DeclareAbstractOutputPort(
            "color_image", lambda: AbstractValue.Make(ImageRgba8U(width, height)),
            self._calc_color, prerequisites_of_calc=ticket | {self._color.ticket()})
        self.DeclareAbstractOutputPort(
            "depth_image", lambda: AbstractValue.Make(ImageDepth32F(width, height)),
            self._calc_depth, prerequisites_of_calc=ticket | {self._depth.ticket()})
        self.DeclareAbstractOutputPort(
            "camera_pose", lambda: AbstractValue.Make(RigidTransform(X_WC_believed)),
            lambda context, output: output.set_value(X_WC_believed),
            prerequisites_of_calc={self.nothing_ticket()})

    def frame(self, context) -> int:
        """The index of the frame the camera reports at the context's time."""
        return int(math.floor(context.get_time() * self._rate + 1e-9))

    def _calc_color(self, context, output) -> None:
        rendered = self._color.Eval(context).data
        rgb = noisy_color(rendered, self._noise, self._gains,
                          frame_rng(self._seed, self.frame(context), COLOR))
        image = output.get_mutable_value()
        image.mutable_data[..., :3] = rgb
        image.mutable_data[..., 3] = 255

    def _calc_depth(self, context, output) -> None:
        rendered = self._depth.Eval(context).data[..., 0]
        depth = noisy_depth(rendered, self._noise, self._fx,
                            frame_rng(self._seed, self.frame(context), DEPTH))
        output.get_mutable_value().mutable_data[..., 0] = depth
