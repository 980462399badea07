"""report.html: one self-contained page per run (figures embedded, no network): how the run
ended, a table of every object with its status and errors, the figures, a timeline of each
arm's moves and the camera's looks, wall time per stage, and links to the replay page and
report.json beside it. Made from the report's JSON document (report.schema.json).
"""

import base64
import html

STYLE = """
body{font:14px/1.45 system-ui,sans-serif;margin:1.5em auto;max-width:1100px;color:#222;
padding:0 1em}
h1{font-size:1.5em;margin:0 0 .3em}h2{font-size:1.15em;margin:1.6em 0 .5em;
border-bottom:1px solid #ddd}
.ending{padding:.6em 1em;border-radius:6px;margin:.6em 0}
.ending.ok{background:#e3f6e6;border:1px solid #59b86a}
.ending.unfinished{background:#fdecea;border:1px solid #d9534f}
table{border-collapse:collapse;width:100%;font-size:13px}
th,td{border-bottom:1px solid #e5e5e5;padding:3px 6px;text-align:left;vertical-align:top}
th{background:#f6f6f6}td.num{text-align:right;font-variant-numeric:tabular-nums}
.status-within_tolerance{color:#1e7d32}.status-out_of_tolerance,.status-no_goal,
.status-not_movable{color:#c62828}.status-out_of_reach{color:#8d6e00}
.figures{display:grid;grid-template-columns:repeat(auto-fill,minmax(480px,1fr));gap:12px}
figure{margin:0}figure img{width:100%;border:1px solid #ddd}
figcaption{font-size:12px;color:#555}
.bar{background:#4a90d9;height:10px;display:inline-block}
.facts{color:#444}.facts span{margin-right:1.2em}
"""
ARM_COLOURS = ("#e63c28", "#286ee6", "#28aa46", "#c87814")  # as figures.ARM_COLOURS
CAPTIONS = {
    "final.png": "The table at the end, the arms parked: goals dashed (green reached, red not), "
                 "arrows from each goal to where the object ended (ten times longer when "
                 "under 1 cm).",
    "overlay.png": "Goal vs final: the imagined scene and the end blended half and half.",
    "initial.png": "The table at the start, as the camera sees it.",
    "imagined.png": "The chosen imagined scene, its goal slots outlined.",
    "paths.png": "The carried paths, one colour per arm.",
}
FIGURE_ORDER = ("final.png", "overlay.png", "initial.png", "imagined.png", "paths.png")


def _e(value) -> str:
    return html.escape("" if value is None else str(value))


def _mm(v) -> str:
    return "&ndash;" if v is None else f"{1000 * v:.1f}"


def _rad(v) -> str:
    return "&ndash;" if v is None else f"{v:.4f}"


def render(data: dict, images: dict) -> str:
    """The page for a report's JSON document and its figures (name -> PNG bytes)."""
    parts = [_header(data), _objects(data), _figures(images), _timeline(data),
             _stages(data), _perception(data), _goal(data), _links(data)]
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{_e(data['scenario']['name'])}: run report</title>"
            f"<style>{STYLE}</style></head>\n<body>\n" + "\n".join(parts) +
            # Marks how many figures the browser decoded (test_report_page checks it).
            "\n<script>window.addEventListener('load',()=>{document.body.dataset."
            "imagesLoaded=[...document.images].filter(i=>i.naturalWidth>0).length;});"
            "</script>\n</body></html>\n")


def _header(d: dict) -> str:
    e, sim, tot, tol = d["ending"], d["simulation"], d["totals"], d["tolerances"]
    ok = e["exit_status"] == 0
    rtf = sim["realtime_factor"]
    cap = f"{sim['max_duration_s']:g} s" + (" (automatic)" if sim["max_duration_automatic"]
                                            else "")
    left = ""
    if e["left"]:
        left = f"<br>left: {_e(', '.join(e['left']))}"
    if e["out_of_reach"]:
        left += f"<br>out of every arm's reach: {_e(', '.join(e['out_of_reach']))}"
    v = d["versions"]
    return (f"<h1>{_e(d['scenario']['name'])}</h1>"
            f"<div class=\"facts\"><span>scenario file {_e(d['scenario']['source'])}</span>"
            f"<span>seed {d['scenario']['seed']}</span>"
            f"<span>{len(d['robots'])} arm(s): "
            f"{_e(', '.join(r['name'] + ' (' + r['kind'] + ')' for r in d['robots']))}</span>"
            f"</div>"
            f"<div class=\"ending {'ok' if ok else 'unfinished'}\" id=\"ending\">"
            f"<b>ended: {_e(e['name'])}</b> &mdash; {_e(e['reason'])}; exit status "
            f"{e['exit_status']}<br>{tot['within_tolerance']} of {tot['objects']} object(s) "
            f"within tolerance ({1000 * tol['position_m']:g} mm, {tol['yaw_rad']:g} rad); "
            f"{tot['reachable']} reachable{left}</div>"
            f"<div class=\"facts\"><span>simulated {sim['simulated_s']:.2f} s of at most "
            f"{_e(cap)}</span><span>wall {d['wall_time_s']:.1f} s</span>"
            + (f"<span>real-time factor {rtf:.2f}</span>" if rtf is not None else "")
            + f"<span>rearrange-drake {_e(v['rearrange_drake'])}, Drake {_e(v['drake'])}, "
              f"Python {_e(v['python'])}</span></div>")


def _objects(d: dict) -> str:
    rows = []
    for o in d["objects"]:
        yaw = o["yaw_error_rad"]
        rows.append(
            f"<tr><td>{_e(o['name'])}</td><td>{_e(o['class'])}</td>"
            f"<td class=\"status-{_e(o['status'])}\">{_e(o['status'].replace('_', ' '))}</td>"
            f"<td class=\"num\">{_mm(o['position_error_m'])}</td>"
            f"<td class=\"num\">{_rad(yaw)}</td><td class=\"num\">{_mm(o['moved_m'])}</td>"
            f"<td>{_e(', '.join(o['arms']) or '-')}</td><td class=\"num\">{o['moves']}</td>"
            f"<td>{_e(o['reason'] or '')}</td></tr>")
    t = d["totals"]
    return ("<h2>Objects</h2><table id=\"objects\"><thead><tr><th>object</th><th>class</th>"
            "<th>status</th><th>position error (mm)</th><th>yaw error (rad)</th>"
            "<th>moved (mm)</th><th>arms</th><th>moves</th><th>why</th></tr></thead><tbody>"
            + "".join(rows) + "</tbody></table>"
            f"<p class=\"facts\"><span>position error mean {_mm(t['position_error_m_mean'])} "
            f"mm, max {_mm(t['position_error_m_max'])} mm</span><span>yaw error mean "
            f"{_rad(t['yaw_error_rad_mean'])} rad, max {_rad(t['yaw_error_rad_max'])} rad"
            "</span><span>" + ("no bystanders" if t["bystander_disturbance_m_max"] is None else
                               f"bystanders moved at most "
                               f"{_mm(t['bystander_disturbance_m_max'])} mm") +
            f"</span><span>{t['collisions']} unplanned arm contact(s)</span>"
            f"<span>{t['arm_self_contacts']} arm self-contact(s)</span></p>")


def _figures(images: dict) -> str:
    cells = []
    for name in [n for n in FIGURE_ORDER if n in images] + \
            [n for n in images if n not in FIGURE_ORDER]:
        data = base64.b64encode(images[name]).decode("ascii")
        cells.append(f"<figure><img src=\"data:image/png;base64,{data}\" alt=\"{_e(name)}\">"
                     f"<figcaption><b>{_e(name)}</b> {_e(CAPTIONS.get(name, ''))}</figcaption>"
                     f"</figure>")
    return "<h2>Figures</h2><div class=\"figures\">" + "".join(cells) + "</div>"


def _timeline(d: dict) -> str:
    """An SVG: a row per arm, a bar per move (buffer moves pale), a line per look of the
    camera, the end of the run."""
    arms = [r["name"] for r in d["robots"]]
    moves = d["execution"]["moves"]
    end = max([d["simulation"]["simulated_s"]] + [m["t_end_s"] for m in moves] + [1.0])
    width, left, row, top = 1000, 90, 34, 26
    x = lambda t: left + (width - left - 10) * t / end
    height = top + row * len(arms) + 30
    svg = [f"<svg id=\"timeline\" width=\"100%\" "
           f"viewBox=\"0 0 {width} {height}\" font-size=\"11\">"]
    step = next(s for s in (1, 2, 5, 10, 20, 30, 60, 120, 300, 600, 1e9) if end / s <= 12)
    t = 0.0
    while t <= end + 1e-9:
        svg.append(f"<line x1=\"{x(t):.1f}\" y1=\"{top - 4}\" x2=\"{x(t):.1f}\" "
                   f"y2=\"{height - 24}\" stroke=\"#eee\"/><text x=\"{x(t):.1f}\" "
                   f"y=\"{height - 10}\" text-anchor=\"middle\" fill=\"#666\">{t:g} s</text>")
        t += step
    for k, arm in enumerate(arms):
        y = top + k * row
        colour = ARM_COLOURS[k % len(ARM_COLOURS)]
        svg.append(f"<text x=\"4\" y=\"{y + row / 2 + 4:.0f}\">{_e(arm)}</text>")
        for m in (m for m in moves if m["arm"] == arm):
            x0, x1 = x(m["t_start_s"]), x(m["t_end_s"])
            what = f"{m['object'] or m['class']}" + (" to a buffer spot" if m["buffer"] else "")
            svg.append(f"<rect class=\"move\" x=\"{x0:.1f}\" y=\"{y + 4}\" "
                       f"width=\"{max(1.0, x1 - x0):.1f}\" height=\"{row - 10}\" "
                       f"fill=\"{colour}\" fill-opacity=\"{0.45 if m['buffer'] else 0.85}\">"
                       f"<title>round {m['round']}: {_e(what)}, {m['t_start_s']:.1f}-"
                       f"{m['t_end_s']:.1f} s</title></rect>")
            if x1 - x0 > 40:
                svg.append(f"<text x=\"{(x0 + x1) / 2:.1f}\" y=\"{y + row / 2 + 3:.0f}\" "
                           f"text-anchor=\"middle\" fill=\"white\">{_e(m['class'])}</text>")
    for c in d["perception"]["captures"]:
        cx = x(c["t_s"])
        anchor = "end" if cx > width - 60 else "start"  # a late look's label stays inside
        svg.append(f"<line x1=\"{cx:.1f}\" y1=\"{top - 6}\" x2=\"{cx:.1f}\" "
                   f"y2=\"{height - 24}\" stroke=\"#555\" stroke-dasharray=\"3,2\"/>"
                   f"<text x=\"{cx + (2 if anchor == 'start' else -2):.1f}\" y=\"{top - 10}\" "
                   f"text-anchor=\"{anchor}\" fill=\"#555\">look {c['capture_id']}</text>")
    t_end = d["simulation"]["simulated_s"]
    svg.append(f"<line x1=\"{x(t_end):.1f}\" y1=\"{top - 6}\" x2=\"{x(t_end):.1f}\" "
               f"y2=\"{height - 24}\" stroke=\"#000\" stroke-width=\"2\"/>")
    svg.append("</svg>")
    return ("<h2>Timeline</h2><p class=\"facts\">Each arm's moves (pale: to a buffer spot; "
            "hover for the object and times), the camera's looks (dashed) and the end of "
            f"the run ({_e(d['ending']['name'])}, {t_end:.1f} s).</p>" + "".join(svg))


def _stages(d: dict) -> str:
    stages = d["timings"]["stage_s"]
    calls = d["timings"]["stage_calls"]
    total = sum(stages.values()) or 1.0
    rows = "".join(f"<tr><td>{_e(k)}</td><td class=\"num\">{v:.2f}</td>"
                   f"<td class=\"num\">{calls.get(k, 0)}</td><td><span class=\"bar\" "
                   f"style=\"width:{300 * v / total:.0f}px\"></span></td></tr>"
                   for k, v in sorted(stages.items(), key=lambda kv: -kv[1]))
    other = "".join(f"<span>{_e(k[:-2])} {v:.2f} s</span>" for k, v in d["timings"].items()
                    if k.endswith("_s") and k != "stage_s" and isinstance(v, (int, float)))
    return ("<h2>Stage timings (wall seconds)</h2><table id=\"stages\"><thead><tr><th>stage"
            "</th><th>s</th><th>calls</th><th></th></tr></thead><tbody>" + rows +
            f"</tbody></table><p class=\"facts\">{other}</p>")


def _perception(d: dict) -> str:
    rows = "".join(f"<tr><td class=\"num\">{c['capture_id']}</td><td class=\"num\">"
                   f"{c['t_s']:.1f}</td><td class=\"num\">{len(c['objects'])}</td><td>"
                   f"{_e(', '.join(o['class'] for o in c['objects']))}"
                   f"{' &mdash; ' + _e(c['error']) if c['error'] else ''}</td></tr>"
                   for c in d["perception"]["captures"])
    return (f"<h2>Perception ({_e(d['perception']['backend'])})</h2><table id=\"captures\">"
            "<thead><tr><th>look</th><th>t (s)</th><th>objects</th><th>classes seen</th>"
            "</tr></thead><tbody>" + (rows or "<tr><td colspan=\"4\">no look: the run ended "
                                      "before the arms parked</td></tr>") + "</tbody></table>")


def _goal(d: dict) -> str:
    g = d["goal"]
    rows = "".join(f"<tr><td class=\"num\">{c['index']}</td><td>{_e(c['category'])}</td>"
                   f"<td class=\"num\">{c['extra']}</td><td class=\"num\">{c['tidiness']:.3f}"
                   f"</td><td>{'yes' if c['reachable'] else 'no'}</td></tr>"
                   for c in g["candidates"])
    head = (f"prompt: \"{_e(g['prompt'])}\"; tidiness {g['tidiness']:.3f}" if g["valid"]
            else f"no goal: {_e(g['reason'])}")
    return (f"<h2>Imagined goal</h2><p>{head}</p><table id=\"candidates\"><thead><tr><th>"
            "candidate</th><th>category</th><th>extra objects</th><th>tidiness</th>"
            "<th>every move doable</th></tr></thead><tbody>" + rows + "</tbody></table>")


def _links(d: dict) -> str:
    links = ["<a href=\"report.json\">report.json</a> (every figure, SI units)"]
    if "replay.html" in d["files"]:
        links.insert(0, "<a id=\"replay\" href=\"replay.html\">replay.html</a> (the run in "
                        "3-D, Meshcat)")
    return "<h2>Files</h2><p>" + " &middot; ".join(links) + "</p>"
