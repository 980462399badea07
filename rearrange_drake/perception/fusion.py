"""Several camera frames of a still scene fused into one: the colour averaged; per pixel, the
depth averaged over the frames that saw it (invalid: 0 or not finite) and agree with their
median within AGREEMENT. Noise falls by about the square root of the frames, and averaging
(not the median alone) keeps depth finer than a quantised camera's steps; a pixel that a depth
edge's jitter reaches in a minority of frames keeps the majority's depth."""

import numpy as np

FUSED_FRAMES = 5  # frames a capture fuses from a noisy camera: 5 / 30 Hz, 0.17 s still
MIN_VALID_SHARE = 0.5  # of the frames must see a pixel for it to count as valid
AGREEMENT = 0.006  # m from a pixel's median depth: samples farther are another surface


def fuse(frames) -> tuple[np.ndarray, np.ndarray]:
    """(rgb (H, W, 3) uint8, depth (H, W) float32 m, nan where too few frames saw it) of the
    frames [(rgb (H, W, 3+) uint8, depth (H, W) m), ...] (one frame: returned as it is)."""
    if len(frames) == 1:
        rgb, depth = frames[0]
        return rgb[..., :3], depth
    n = len(frames)
    total = np.zeros(frames[0][0].shape[:2] + (3,), np.uint16)
    for rgb, _ in frames:
        total += rgb[..., :3]
    rgb = ((total + n // 2) // n).astype(np.uint8)
    depths = [np.asarray(d, np.float32) for _, d in frames]
    valid = [np.isfinite(d) & (d > 0) for d in depths]
    count = np.sum(valid, axis=0)
    enough = count >= max(1, int(np.ceil(MIN_VALID_SHARE * n)))
    # The median of each pixel's valid samples: sorted with the invalid ones last (inf), the
    # middle one or two of the first `count`.
    ordered = _sorted([np.where(v, d, np.inf) for d, v in zip(depths, valid)])
    lo = np.maximum(count - 1, 0) // 2
    hi = np.maximum(count, 1) // 2
    median = 0.5 * (np.choose(lo, ordered) + np.choose(hi, ordered))
    total_depth = np.zeros(median.shape, np.float32)
    agreeing = np.zeros(median.shape, np.int16)
    with np.errstate(invalid="ignore", divide="ignore"):  # pixels no frame saw: nan
        for d, v in zip(depths, valid):
            agree = v & (np.abs(d - median) <= AGREEMENT)
            total_depth += np.where(agree, d, 0.0)
            agreeing += agree
        depth = np.where(enough, total_depth / agreeing, np.nan).astype(np.float32)
    return rgb, depth


def _sorted(arrays: list) -> list:
    """The arrays sorted elementwise (odd-even transposition: len passes of min/max, fast for
    the few frames of a capture)."""
    out = list(arrays)
    for step in range(len(out)):
        for i in range(step % 2, len(out) - 1, 2):
            out[i], out[i + 1] = np.minimum(out[i], out[i + 1]), np.maximum(out[i], out[i + 1])
    return out
