"""Removing extra objects from the chosen imagined scene (paper Sect. III-E.3).

The masked region is filled from a background image of the empty table (a user-editable set
in imagination/data/backgrounds/, or a folder the scenario names), and its seam blended with
OpenCV's inpainting; without a background, cv2.inpaint fills the region alone.
"""

from pathlib import Path

import cv2
import numpy as np

DEFAULT_BACKGROUNDS = Path(__file__).resolve().parent / "data" / "backgrounds"
GROW_PX = 3  # masks grow this much: object edges blur into the table
SEAM_PX = 2


def load_backgrounds(folder=None) -> list[np.ndarray]:
    folder = Path(folder or DEFAULT_BACKGROUNDS)
    images = []
    for path in sorted(folder.glob("*.png")):
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is not None:
            images.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    return images


def remove_objects(rgb: np.ndarray, masks, background: np.ndarray | None = None) -> np.ndarray:
    """The image with every masked object removed (RGB uint8, same size)."""
    rgb = np.ascontiguousarray(rgb[..., :3]).astype(np.uint8)
    if not masks:
        return rgb.copy()
    kernel = np.ones((2 * GROW_PX + 1, 2 * GROW_PX + 1), np.uint8)
    region = cv2.dilate(np.logical_or.reduce(list(masks)).astype(np.uint8), kernel)
    out = rgb.copy()
    if background is not None:
        bg = cv2.resize(background[..., :3], (rgb.shape[1], rgb.shape[0]),
                        interpolation=cv2.INTER_AREA)
        out[region > 0] = bg[region > 0]
        seam = cv2.dilate(region, np.ones((3, 3), np.uint8)) - cv2.erode(
            region, np.ones((2 * SEAM_PX + 1,) * 2, np.uint8))
        return cv2.inpaint(out, seam, 3, cv2.INPAINT_TELEA)
    return cv2.inpaint(out, region, 5, cv2.INPAINT_TELEA)
