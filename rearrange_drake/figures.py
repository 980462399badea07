"""The run's figures as PNG bytes: each camera image with a title, a legend, the objects'
outlines, their goal outlines and error arrows, so a person reads it without help.

- initial.png: the table at t = 0, each object outlined and named;
- final.png: the table at the end with the arms parked, each goal outlined (green: within
  tolerance, red: not) and an arrow from the goal to where the object ended (ERROR_SCALE
  times its length);
- imagined.png: the chosen imagined scene, its goal slots outlined;
- paths.png: the carried LfD paths over the initial image, one colour per arm (named in the
  legend), a dot at each pick, a ring at each place, buffer moves dashed;
- overlay.png: the imagined scene and the final image blended half and half, the goal
  outlines dashed over the final ones: where they agree the image is sharp.

Drawn with matplotlib's object API (Figure and its Agg canvas), so no global backend is set.
Poses come from the report's records (report.schema.json): metres, radians, world frame.
"""

import io
import textwrap

import numpy as np

from rearrange_drake.geometry import rotation_2d
from rearrange_drake.models import TABLE_HEIGHT, load_catalogue

ERROR_SCALE = 10.0  # error arrows shorter than SCALED_BELOW are drawn this many times longer
SCALED_BELOW = 0.01  # m
FIG_SIZE = (8.0, 6.9)  # inches, at DPI: the 640 x 480 image, a title above, a legend below
DPI = 100
ARM_COLOURS = ("#e63c28", "#286ee6", "#28aa46", "#c87814")
WITHIN, OUTSIDE, FINAL = "#1a9c2e", "#e8251b", "#1f4fbf"  # readable on the pale table
GOAL_DASH = (0, (4, 2))


def outline_px(camera, label: str, xy, yaw: float, z: float = TABLE_HEIGHT) -> np.ndarray:
    """The image outline (5 x 2 pixel coordinates, closed, image-centre convention of imshow)
    of a `label` object's footprint box at (xy, yaw) resting at height z."""
    lo, hi = load_catalogue()[label].bounds()
    local = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]],
                      [lo[0], lo[1]]])
    world = local @ rotation_2d(yaw).T + np.asarray(xy, float)[:2]
    mid = z + (hi[2] - lo[2]) / 2  # half way up: a tall object's outline fits its sides
    return point_px(camera, world, mid)


def point_px(camera, xy, z: float = TABLE_HEIGHT) -> np.ndarray:
    """Pixel coordinates (imshow's convention: pixel k spans k - 0.5 .. k + 0.5) of table
    points (..., 2) at height z."""
    xy = np.atleast_2d(np.asarray(xy, float))
    return camera.project(np.column_stack([xy, np.full(len(xy), z)])) - 0.5


def _line(*args, **kwargs):
    """A legend's matplotlib Line2D."""
    from matplotlib.lines import Line2D
    return Line2D(*args, **kwargs)


def _figure(rgb: np.ndarray, title: str):
    # matplotlib (0.4 s to import) only where a figure is drawn: a batch run that keeps no
    # outputs, and its worker, never import it (test_run:
    # test_a_run_without_a_folder_reports_the_same_and_writes_nothing)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=FIG_SIZE, dpi=DPI)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.01, 0.1, 0.98, 0.8))
    ax.imshow(rgb, interpolation="nearest")
    ax.set_xlim(-0.5, rgb.shape[1] - 0.5)
    ax.set_ylim(rgb.shape[0] - 0.5, -0.5)
    ax.set_axis_off()
    fig.suptitle("\n".join(textwrap.wrap(title, 90)), fontsize=11, y=0.985)
    return fig, ax


def _legend(fig, handles) -> None:
    fig.legend(handles=handles, loc="lower center", ncol=min(4, len(handles)), fontsize=8,
               frameon=False, bbox_to_anchor=(0.5, 0.0))


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    return buf.getvalue()


CHAR_PX, LINE_PX = 4.6, 11.0  # a label's size in image pixels per character, and its height


def _label(ax, outline: np.ndarray, text: str, colour: str = "white") -> None:
    """text beside an outline (pixel points), hiding nothing of the object nor another label:
    the first of above, below, right, left and further up or down that overlaps no label
    placed on these axes (ax._labels) and stays in the image."""
    placed = ax.__dict__.setdefault("_labels", [])
    w, h = CHAR_PX * len(text) + 4, LINE_PX
    lo, hi = outline.min(axis=0), outline.max(axis=0)
    cx, cy = (lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2
    candidates = [(cx, lo[1] - 3 - h / 2), (cx, hi[1] + 3 + h / 2),
                  (hi[0] + 4 + w / 2, cy), (lo[0] - 4 - w / 2, cy)]
    candidates += [(cx, lo[1] - 3 - h / 2 - k * h) for k in range(1, 8)]
    candidates += [(cx, hi[1] + 3 + h / 2 + k * h) for k in range(1, 8)]
    width, height = ax.get_xlim()[1], ax.get_ylim()[0]

    def free(x, y):
        inside = w / 2 <= x <= width - w / 2 and h / 2 <= y <= height - h / 2
        return inside and all(abs(x - px) > (w + pw) / 2 or abs(y - py) > (h + ph) / 2
                              for px, py, pw, ph in placed)

    x, y = next(((x, y) for x, y in candidates if free(x, y)), candidates[0])
    placed.append((x, y, w, h))
    ax.text(x, y, text, fontsize=7, color=colour, ha="center", va="center",
            bbox={"boxstyle": "round,pad=0.15", "fc": "black", "alpha": 0.6, "lw": 0})


def _z(o: dict) -> float:
    return o["final"]["xyz_m"][2]


def initial_figure(data: dict, camera, rgb: np.ndarray) -> bytes:
    n = len(data["objects"])
    fig, ax = _figure(rgb, f"{data['scenario']['name']}: the table at the start (t = 0 s), "
                           f"{n} object(s)")
    for o in data["objects"]:
        p = o["initial"]
        px = outline_px(camera, o["class"], p["xyz_m"][:2], p["yaw_rad"], p["xyz_m"][2])
        ax.plot(px[:, 0], px[:, 1], color=FINAL, lw=1.2)
        _label(ax, px, o["name"])
    _legend(fig, [_line([], [], color=FINAL, lw=1.2, label="object (its true footprint)")])
    return _png(fig)


def _goal_marks(ax, data: dict, camera, final_outline: bool = True) -> None:
    """Per object with a goal: its goal outline (dashed; green within tolerance, red not),
    its final outline, and an arrow from the goal to the final position (ERROR_SCALE times its
    length when shorter than SCALED_BELOW); labelled with its name and errors."""
    for o in data["objects"]:
        f = o["final"]
        if final_outline:
            px = outline_px(camera, o["class"], f["xyz_m"][:2], f["yaw_rad"], f["xyz_m"][2])
            ax.plot(px[:, 0], px[:, 1], color=FINAL, lw=1.1)
        if o["goal"] is None:
            _label(ax, point_px(camera, f["xyz_m"][:2], _z(o)),
                   f"{o['name']}: {o['status'].replace('_', ' ')}", "#ff8a80")
            continue
        colour = WITHIN if o["within_tolerance"] else OUTSIDE
        g = o["goal"]
        px = outline_px(camera, o["class"], g["xy_m"], g["yaw_rad"], _z(o))
        ax.plot(px[:, 0], px[:, 1], color=colour, lw=1.4, ls=GOAL_DASH)
        goal_xy = np.array(g["xy_m"])
        scale = ERROR_SCALE if o["position_error_m"] < SCALED_BELOW else 1.0
        tip_xy = goal_xy + scale * (np.array(f["xyz_m"][:2]) - goal_xy)
        base, tip = point_px(camera, [goal_xy, tip_xy], _z(o))
        if np.linalg.norm(tip - base) >= 1.0:
            ax.annotate("", xy=tip, xytext=base, arrowprops={"arrowstyle": "-|>",
                                                             "color": colour, "lw": 1.4})
        else:
            ax.plot(*base, marker="o", ms=3, color=colour)
        _label(ax, px, f"{o['name']}: {1000 * o['position_error_m']:.1f} mm, "
                       f"{np.degrees(o['yaw_error_rad']):.1f} deg",
               "#8ff0a0" if o["within_tolerance"] else "#ff8a80")


def _goal_legend(fig, final_label: str = "where it ended") -> None:
    _legend(fig, [
        _line([], [], color=WITHIN, lw=1.4, ls=GOAL_DASH,
              label="goal, reached (within tolerance)"),
        _line([], [], color=OUTSIDE, lw=1.4, ls=GOAL_DASH, label="goal, not reached"),
        _line([], [], color=FINAL, lw=1.1, label=final_label),
        _line([], [], color="#aaaaaa", lw=1.4, marker=">", markevery=[-1],
              label=f"goal -> end (x{ERROR_SCALE:g} under {100 * SCALED_BELOW:g} cm)")])


def final_figure(data: dict, camera, rgb: np.ndarray) -> bytes:
    tot, ending = data["totals"], data["ending"]
    fig, ax = _figure(rgb, f"{data['scenario']['name']}: the table at the end "
                           f"(t = {data['simulation']['simulated_s']:.1f} s, arms parked); "
                           f"ended {ending['name']}, {tot['within_tolerance']} of "
                           f"{tot['objects']} within tolerance")
    _goal_marks(ax, data, camera)
    _goal_legend(fig)
    return _png(fig)


def imagined_figure(data: dict, camera, rgb: np.ndarray) -> bytes:
    goal = data["goal"]
    fig, ax = _figure(rgb, f"imagined tidy layout: \"{goal['prompt'] or ''}\" (tidiness "
                           f"{goal['tidiness'] if goal['tidiness'] is not None else '-'})")
    z = TABLE_HEIGHT
    for s in goal["slots"]:
        px = outline_px(camera, s["class"], s["xy_m"], s["yaw_rad"], z)
        ax.plot(px[:, 0], px[:, 1], color=WITHIN, lw=1.2, ls=GOAL_DASH)
        _label(ax, px, s["class"], "#8ff0a0")
    _legend(fig, [_line([], [], color=WITHIN, lw=1.2, ls=GOAL_DASH, label="goal slot")])
    return _png(fig)


def paths_figure(data: dict, camera, rgb: np.ndarray, records) -> bytes:
    arms = [r["name"] for r in data["robots"]]
    kinds = {r["name"]: r["kind"] for r in data["robots"]}
    fig, ax = _figure(rgb, f"{data['scenario']['name']}: the carried paths (learned from "
                           f"demonstration), {len(records)} move(s), over the initial image")
    for record in records:
        colour = ARM_COLOURS[arms.index(record.arm) % len(ARM_COLOURS)]
        xy = np.array(record.path_xy)
        if len(xy) < 2:
            continue
        px = point_px(camera, xy)
        ax.plot(px[:, 0], px[:, 1], color=colour, lw=1.8, ls="--" if record.buffer else "-")
        ax.plot(*px[0], marker="o", ms=5, color=colour)
        ax.plot(*px[-1], marker="o", ms=8, mfc="none", mew=1.6, color=colour)
    handles = [_line([], [], color=ARM_COLOURS[k % len(ARM_COLOURS)], lw=1.8,
                     label=f"{a} ({kinds[a]})") for k, a in enumerate(arms)]
    handles += [_line([], [], color="#cccccc", marker="o", ls="", ms=5, label="pick"),
                _line([], [], color="#cccccc", marker="o", ls="", ms=8, mfc="none",
                      label="place"),
                _line([], [], color="#cccccc", ls="--", label="to a buffer spot")]
    _legend(fig, handles)
    return _png(fig)


def overlay_figure(data: dict, camera, final_rgb: np.ndarray, goal_rgb: np.ndarray) -> bytes:
    blend = (0.5 * final_rgb.astype(float) + 0.5 * goal_rgb[:, :, :3].astype(float))
    tot = data["totals"]
    fig, ax = _figure(blend.astype(np.uint8),
                      f"{data['scenario']['name']}: goal vs final -- the imagined scene and "
                      f"the end blended half and half; {tot['within_tolerance']} of "
                      f"{tot['objects']} within tolerance")
    _goal_marks(ax, data, camera)
    _goal_legend(fig, final_label="where it ended (plant)")
    return _png(fig)


def run_figures(data: dict, camera, initial_rgb, final_rgb, goal_rgb, records) -> dict:
    """name -> PNG bytes of every figure the run has (imagined and overlay need a goal
    image)."""
    out = {"initial.png": initial_figure(data, camera, initial_rgb),
           "final.png": final_figure(data, camera, final_rgb)}
    if goal_rgb is not None:
        out["imagined.png"] = imagined_figure(data, camera, goal_rgb[:, :, :3])
    out["paths.png"] = paths_figure(data, camera, initial_rgb, records)
    if goal_rgb is not None and data["goal"]["valid"]:
        out["overlay.png"] = overlay_figure(data, camera, final_rgb, goal_rgb)
    return out
