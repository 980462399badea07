"""What a real RGB-D camera reports, given what the renderer drew: a noise model in numpy.

`SensorNoise` holds the parameters; `PRESETS` the realistic ones; `apply_noise(rgb, depth,
noise, fx, rng)` turns one rendered frame into one camera frame. systems/sensor.py wraps it in
a LeafSystem between the station's RgbdSensor and perception; a user's own camera driver
stands in for both.

Depth, in this order (after the pipeline of Handa et al., "A benchmark for RGB-D visual
odometry, 3D reconstruction and SLAM", ICRA 2014, which adds lateral jitter, then axial noise,
then disparity quantisation):

1. lateral noise: each pixel reads the depth of a neighbour displaced by N(0, sigma_L) pixels
   along u and v (nearest, so depth edges jitter without mixing depths);
2. axial noise: z += N(0, sigma(z)), sigma(z) = a + b (z - z0)^2;
3. quantisation: inverse depth rounded to steps of q (1/m), so the depth step grows as q z^2
   (a disparity step), then to the driver's depth unit;
4. invalid pixels, reported as 0 as real drivers do: where the projector (structured light)
   or the second camera (stereo) is occluded by something nearer, i.e. where a pixel k pixels
   towards the baseline is nearer by more than k / (f b) in inverse depth (the shadow of a
   depth step); and a random share of dead pixels.

Colour: a slight Gaussian blur (optics and demosaicing), a gain (exposure) and white balance
drawn once per run, then Poisson-Gaussian noise, variance alpha * y + sigma_read^2 in 8-bit
units (Foi, Trimeche, Katkovnik and Egiazarian, "Practical Poissonian-Gaussian noise modeling
and fitting for single-image raw-data", IEEE TIP 2008), rounded and clipped.

Extrinsic calibration error: the camera's true pose differs from the one the robot believes
by a seeded offset (position_sigma per axis, angle_sigma about a random axis), zero in the
presets: no closed loop sees it without calibrating.

Randomness: per frame from (seed, frame index, colour or depth); per run (gain, white balance,
extrinsics) from (seed, RUN_STREAM). The same seed and frame give the same frame.
"""

import dataclasses as dc
import functools
import math

import cv2
import numpy as np

RUN_STREAM = 0x5E2504  # the per-run draws' stream key, beside the per-frame ones
MAX_SHADOW_PX = 24  # pixels searched towards the baseline for an occluder (bounded)


@dc.dataclass(frozen=True)
class SensorNoise:
    """Parameters of the camera model (SI units; colour in 8-bit digital numbers, DN)."""
    axial_sigma: float = 0.0  # a: axial sigma at z0 (m)
    axial_growth: float = 0.0  # b: its growth with (z - z0)^2 (1/m)
    axial_z0: float = 0.0  # z0 (m)
    lateral_sigma_px: float = 0.0  # sigma_L (pixels)
    inverse_depth_step: float = 0.0  # q (1/m): the depth step is q z^2; 0 = none
    depth_unit: float = 0.0  # m: the driver's depth resolution; 0 = none
    baseline: float = 0.0  # m between camera and projector (or second camera): shadows; 0 = none
    dead_pixel_share: float = 0.0  # random invalid pixels
    blur_sigma_px: float = 0.0
    gain_range: float = 0.0  # exposure gain drawn from 1 +- this, once per run
    white_balance_sigma: float = 0.0  # per-channel gain sigma, once per run
    shot_noise: float = 0.0  # alpha (DN): variance per DN of signal
    read_noise: float = 0.0  # sigma_read (DN)
    extrinsic_position_sigma: float = 0.0  # m per axis, once per run
    extrinsic_angle_sigma: float = 0.0  # rad, once per run

    @property
    def is_none(self) -> bool:
        return all(getattr(self, f.name) == 0.0 for f in dc.fields(self))

    def axial_sigma_at(self, z):
        """sigma(z) = a + b (z - z0)^2 (m), z in m (array or number)."""
        return self.axial_sigma + self.axial_growth * (z - self.axial_z0) ** 2


KINECT = SensorNoise(
    # Nguyen, Izadi and Lovell, "Modeling Kinect sensor noise for improved 3D reconstruction
    # and tracking", 3DIMPVT 2012: axial sigma_z = 0.0012 + 0.0019 (z - 0.4)^2 m (surfaces up
    # to 60 degrees from the axis), lateral sigma about 0.8 px.
    axial_sigma=0.0012, axial_growth=0.0019, axial_z0=0.4, lateral_sigma_px=0.8,
    # Khoshelham and Oude Elberink, "Accuracy and resolution of Kinect depth data", Sensors
    # 2012: depth from a disparity measured in 1/8 px, f = 580 px, baseline 7.5 cm, so the
    # inverse-depth step is (1/8) / (580 * 0.075) = 2.87e-3 1/m (a 2.9 mm depth step at 1 m);
    # the driver reports millimetres.
    inverse_depth_step=(1 / 8) / (580 * 0.075), depth_unit=0.001, baseline=0.075,
    # Isolated dead pixels, beside the shadows: 'about 1 %' (issue 15's measurement setting;
    # the causes are reviewed by Mallick, Das and Majumdar, IEEE Sensors J. 2014).
    dead_pixel_share=0.01,
    # Colour: a Bayer sensor's demosaicing softens edges by about half a pixel; auto exposure
    # and white balance vary by a few per cent between sessions; Poisson-Gaussian noise of a
    # few DN at mid grey (Foi et al. 2008 model; alpha and sigma_read chosen for a consumer
    # 8-bit sensor in indoor light: sigma 3 DN at 128).
    blur_sigma_px=0.5, gain_range=0.05, white_balance_sigma=0.02, shot_noise=0.05,
    read_noise=1.5)

D435 = SensorNoise(
    # Grunnet-Jepsen, Sweetser and Woodfill, "Best-known-methods for tuning Intel RealSense
    # D400 depth cameras for best performance", Intel white paper 2018: RMS depth error
    # z^2 * s / (f * B) with subpixel s = 0.08 px, B = 50 mm, f = 447 px (848 x 480, 87 deg
    # HFOV): 3.6e-3 z^2 m.
    axial_sigma=0.0, axial_growth=0.08 / (447 * 0.050), axial_z0=0.0, lateral_sigma_px=0.5,
    # Disparity in 1/32 px steps (D400 datasheet, subpixel resolution) -> q = (1/32) /
    # (447 * 0.05); depth in millimetres (the z16 stream's default unit).
    inverse_depth_step=(1 / 32) / (447 * 0.050), depth_unit=0.001, baseline=0.050,
    # Stereo matching fails more often than structured light on low-texture patches: 2 %
    # dead pixels (the project's setting; the same white paper discusses fill rate).
    dead_pixel_share=0.02,
    blur_sigma_px=0.5, gain_range=0.05, white_balance_sigma=0.02, shot_noise=0.05,
    read_noise=1.5)

PRESETS = {"none": SensorNoise(), "kinect": KINECT, "d435": D435}


@dc.dataclass(frozen=True)
class RunDraws:
    """What stays fixed over a run: colour gains (3,) and the extrinsic error X_CtrueCbelieved
    as (rotation vector (3,), translation (3,))."""
    gains: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray


def run_draws(noise: SensorNoise, seed: int) -> RunDraws:
    rng = np.random.default_rng([seed, RUN_STREAM])
    gain = 1.0 + rng.uniform(-noise.gain_range, noise.gain_range)
    gains = gain * (1.0 + noise.white_balance_sigma * rng.standard_normal(3))
    axis = rng.standard_normal(3)
    axis /= max(np.linalg.norm(axis), 1e-12)
    angle = noise.extrinsic_angle_sigma * rng.standard_normal()
    translation = noise.extrinsic_position_sigma * rng.standard_normal(3)
    return RunDraws(gains, axis * angle, translation)


COLOR, DEPTH = 0, 1  # the two per-frame streams


def frame_rng(seed: int, frame: int, stream: int) -> np.random.Generator:
    """The draws of one frame's colour (stream COLOR) or depth (DEPTH) image."""
    return np.random.default_rng([seed, int(frame), stream])


def noisy_depth(depth: np.ndarray, noise: SensorNoise, fx: float,
                rng: np.random.Generator) -> np.ndarray:
    """One camera depth frame (H, W) float32, m; 0 where invalid. depth: the rendered depth
    (m along the camera axis; inf or 0 where nothing was hit)."""
    z = np.where(np.isfinite(depth) & (depth > 0), depth, np.nan).astype(np.float32)
    h, w = z.shape
    if noise.lateral_sigma_px > 0:
        jitter = rng.standard_normal((2, h, w), dtype=np.float32) * noise.lateral_sigma_px
        u, v = _pixel_grid(h, w)
        z = cv2.remap(z, u + jitter[0], v + jitter[1], cv2.INTER_NEAREST,
                      borderMode=cv2.BORDER_REPLICATE)
    if noise.axial_sigma > 0 or noise.axial_growth > 0:
        z = z + noise.axial_sigma_at(z) * rng.standard_normal((h, w), dtype=np.float32)
    if noise.inverse_depth_step > 0:
        q = noise.inverse_depth_step
        z = 1.0 / (np.round((1.0 / z) / q) * q)
    if noise.depth_unit > 0:
        z = np.round(z / noise.depth_unit) * noise.depth_unit
    invalid = ~np.isfinite(z) | (z <= 0)
    if noise.baseline > 0:
        invalid |= shadowed(z, fx * noise.baseline)
    if noise.dead_pixel_share > 0:
        invalid |= rng.random((h, w), dtype=np.float32) < noise.dead_pixel_share
    return np.where(invalid, 0.0, z).astype(np.float32)


@functools.cache
def _pixel_grid(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    u.setflags(write=False)
    v.setflags(write=False)
    return u, v


def shadowed(z: np.ndarray, fb: float) -> np.ndarray:
    """Pixels the projector (or the second camera), fb = f * baseline (px m) away along -u,
    cannot see: some pixel k px towards it is nearer by more than k / fb in inverse depth.
    Bounded by MAX_SHADOW_PX shifts."""
    inv = np.where(np.isfinite(z) & (z > 0), 1.0 / z, 0.0).astype(np.float32)
    finite = inv[inv > 0]
    if not len(finite):
        return np.zeros(z.shape, bool)
    reach = min(MAX_SHADOW_PX, int(math.ceil(fb * float(finite.max() - finite.min()))))
    out = np.zeros(z.shape, bool)
    for k in range(1, reach + 1):
        out[:, k:] |= (inv[:, :-k] - inv[:, k:]) * fb > k
    return out


def noisy_color(rgb: np.ndarray, noise: SensorNoise, gains: np.ndarray,
                rng: np.random.Generator) -> np.ndarray:
    """One camera colour frame (H, W, 3) uint8 from the rendered one."""
    y = rgb[..., :3].astype(np.float32)
    if noise.blur_sigma_px > 0:
        y = cv2.GaussianBlur(y, (0, 0), noise.blur_sigma_px)
    y = y * gains.astype(np.float32)
    if noise.shot_noise > 0 or noise.read_noise > 0:
        sigma = np.sqrt(noise.shot_noise * np.maximum(y, 0.0) + noise.read_noise ** 2)
        y = y + sigma * rng.standard_normal(y.shape, dtype=np.float32)
    return np.clip(np.round(y), 0, 255).astype(np.uint8)


def apply_noise(rgb: np.ndarray, depth: np.ndarray, noise: SensorNoise, fx: float, seed: int,
                frame: int) -> tuple[np.ndarray, np.ndarray]:
    """(rgb (H, W, 3) uint8, depth (H, W) float32 m, 0 invalid) of camera frame `frame`."""
    draws = run_draws(noise, seed)
    return (noisy_color(rgb, noise, draws.gains, frame_rng(seed, frame, COLOR)),
            noisy_depth(depth, noise, fx, frame_rng(seed, frame, DEPTH)))
