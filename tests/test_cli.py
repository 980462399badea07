"""The `rearrange-drake` command end to end: run writes its outputs and says how the run
ended; bad input is one line and exit 2; bench writes JSON; the pages load in Chromium."""

import argparse
import base64
import json
import math
import re
import shutil
import struct
import subprocess
import sys

import jsonschema
import pytest

from conftest import SCENARIOS
from rearrange_drake import bench, cli
from rearrange_drake.report import SCHEMA_PATH
from rearrange_drake.models import TABLE_HEIGHT
from rearrange_drake.run import REPLAY_CAMERA, REPLAY_TARGET

SCHEMA = json.loads(SCHEMA_PATH.read_text())


def _cli(*args, timeout=300, cwd=None):
    return subprocess.run([sys.executable, "-m", "rearrange_drake", *args], capture_output=True,
                          text=True, timeout=timeout, cwd=cwd)


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
@pytest.mark.slow
def test_run_writes_report_images_and_pages_and_says_how_it_ended(path, tmp_path):
    out = tmp_path / "out"
    result = _cli("run", str(path), "--out", str(out), "--set", "simulation.max_duration=0.3")
    # Cut short by its cap: an honest ending, exit 3, never 0.
    assert result.returncode == 3, result.stderr
    assert "[simulate] t =   0.30 s (cap 0.3 s)" in result.stderr  # progress on stderr (no tty)
    assert "ended: time_limit -- the 0.3 s limit came in round 0" in result.stdout
    assert "exit status 3" in result.stdout
    assert str(out / "report.json") in result.stdout  # the summary says where the files are
    report = json.loads((out / "report.json").read_text())
    jsonschema.validate(report, SCHEMA)
    assert report["ending"] == {"name": "time_limit", "exit_status": 3, "reason": report[
        "ending"]["reason"], "left": [o["name"] for o in report["objects"]], "out_of_reach": []}
    assert report["simulation"]["simulated_s"] == pytest.approx(0.3)
    for robot in report["robots"]:  # per arm, what it did (nothing yet at 0.3 s)
        assert f"{robot['name']} ({robot['kind']}): 0 move(s), 0.0 s moving" in result.stdout
    assert {"initial.png", "final.png", "paths.png", "replay.html", "report.json",
            "report.html"} <= set(report["files"])
    assert all((out / f).exists() for f in report["files"])
    assert len(report["objects"]) >= 4
    for obj in report["objects"]:  # nothing moves while the arms go to park
        assert obj["final"]["xyz_m"] == pytest.approx(obj["initial"]["xyz_m"], abs=1e-3)
        assert obj["status"] == "no_goal" and obj["reason"] == \
            "time ran out before a goal was imagined"
    html = (out / "replay.html").read_text()
    assert "<html" in html.lower() and "http://" not in html.split("<script")[0]
    assert not list(tmp_path.glob(".partial-*"))  # no staging folder left behind


@pytest.mark.slow
def test_run_without_replay_and_quiet(tmp_path):
    out = tmp_path / "out"
    result = _cli("run", str(SCENARIOS[0]), "--out", str(out), "--quiet",
                  "--set", "simulation.max_duration=0.1", "--set", "outputs.replay=false")
    assert result.returncode == 3, result.stderr
    assert result.stderr == ""
    names = {p.name for p in out.iterdir()}
    assert "replay.html" not in names and {"initial.png", "report.json", "report.html"} <= names


def test_a_bad_out_folder_is_found_at_once(tmp_path):
    """Before anything is simulated: one line naming --out, exit 2, nothing written."""
    afile = tmp_path / "existing_file"
    afile.write_text("mine")
    for out, says in ((afile / "sub", "is a file, not a folder"),
                      (afile, "exists and is not a folder")):
        result = _cli("run", str(SCENARIOS[0]), "--out", str(out), timeout=60)
        assert result.returncode == 2, result.stderr
        assert result.stderr.strip() == f"rearrange-drake: error: --out {out}: " + (
            f"{afile} {says}" if out != afile else says)
        assert result.stdout == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["existing_file"]


def test_bad_scenario_keys_are_one_line(tmp_path):
    result = _cli("run", str(SCENARIOS[0]), "--out", str(tmp_path / "o"),
                  "--set", "simulation.max_duration=-1")
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and "simulation.max_duration: must be 0" in \
        result.stderr
    assert not (tmp_path / "o").exists()


def test_bench_station_runs_and_writes_the_common_shape(tmp_path):
    path = tmp_path / "station.json"
    result = _cli("bench", "station", "--json", str(path), "--repeats", "1", "--duration", "0.2")
    assert result.returncode == 0, result.stderr
    assert "realtime_factor" in result.stdout
    # Progress without a terminal: a line per repeat done.
    assert "[bench station] 1/1 repeats done" in result.stderr
    res = json.loads(path.read_text())
    assert res["benchmark"] == "station"
    assert set(res) == {"benchmark", "metrics", "targets", "cases"}
    assert res["metrics"]["realtime_factor"] > 0
    assert res["targets"]["realtime_factor"]["op"] == ">="
    assert isinstance(res["targets"]["realtime_factor"]["met"], bool)


def test_bench_bad_scenario_is_exit_2(tmp_path):
    result = _cli("bench", "station", "--scenario", str(tmp_path / "missing.yaml"))
    assert result.returncode == 2
    assert "cannot read" in result.stderr and "Traceback" not in result.stderr


def test_bench_e2e_bad_options_are_exit_2(tmp_path):
    result = _cli("bench", "e2e", "--scenarios", "", "--setups", "ur3,octopus")
    assert result.returncode == 2
    assert "--setups: unknown arm setup 'octopus'" in result.stderr
    assert "Traceback" not in result.stderr
    result = _cli("bench", "e2e", "--scenarios", str(tmp_path / "nowhere"))
    assert result.returncode == 2 and "no such folder" in result.stderr
    result = _cli("bench", "e2e", "--scenarios", "", "--tables", "0")
    assert result.returncode == 2 and "nothing to run" in result.stderr
    result = _cli("bench", "e2e", "--scenarios", "", "--objects", "6-3")
    assert result.returncode == 2 and "--objects '6-3': expected 0 <= A <= B" in result.stderr
    result = _cli("bench", "e2e", "--scenarios", "", "--resume")
    assert result.returncode == 2 and "--resume: needs the --out folder" in result.stderr


@pytest.mark.parametrize("args, says", [
    (("--random-tables", "ur3,octopus"), "--random-tables: unknown arm setup 'octopus'"),
    (("--random-tables", "ur3", "--seeds", "9-2"), "--seeds '9-2': expected 0 <= A <= B"),
    (("missing/*.yaml",), "missing/*.yaml: no such scenario file"),
    (("--random-tables", "ur3", "--grid", "execution.max_rounds"), "--grid 'execution."
                                                                   "max_rounds': expected KEY="),
    (("--random-tables", "ur3", "--grid", "execution.max_rounds=2,99"),
     "execution.max_rounds: must lie in 1..20"),
    (("--random-tables", "ur3", "--noise", "fog"), "--noise: unknown preset 'fog'"),
    ((), "nothing to run: give scenario files or --random-tables"),
    (("--random-tables", "ur3", "--address", "auto"), "--address: only with --engine ray"),
    (("--random-tables", "ur3", "--engine", "ray", "--address", "127.0.0.1:1"),
     "--address 127.0.0.1:1: no Ray cluster answers there"),
])
def test_bad_batch_input_is_one_line_and_writes_nothing(args, says, tmp_path, capsys,
                                                         monkeypatch):
    if "ray" in args:
        pytest.importorskip("ray")
    monkeypatch.chdir(tmp_path)
    code = cli.main(["batch", *args, "--out", str(tmp_path / "b"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert err.startswith("rearrange-drake: error: ") and says in err, err
    assert list(tmp_path.iterdir()) == []  # nothing written, not even the folder


def test_a_batch_folder_of_an_earlier_batch_is_not_run_over(tmp_path, capsys):
    (tmp_path / "results.jsonl").write_text("")
    code = cli.main(["batch", "--random-tables", "ur3", "--out", str(tmp_path), "--quiet"])
    assert code == 2 and "holds an earlier batch's results.jsonl; --resume to go on" in \
        capsys.readouterr().err


@pytest.mark.parametrize("args, says", [
    (("perception", "--tables", "0"), "argument --tables: must be an integer of at least 1, "
                                      "got 0"),
    (("e2e", "--jobs", "0"), "argument --jobs: must be an integer of at least 1, got 0"),
    (("e2e", "--touching", "1.5"), "argument --touching: must be a number in [0, 1], got 1.5"),
    (("e2e", "--engine", "spark"), "argument --engine: invalid choice: 'spark'"),
    (("e2e", "--tables", "many"), "argument --tables: expected an integer of at least 0, "
                                  "got 'many'"),
    (("station", "--duration", "-1"), "argument --duration: must be a number above 0, got -1"),
    (("imagination", "--extra-rate", "1.5"), "argument --extra-rate: must be a number in "
                                             "[0, 1], got 1.5"),
    (("lfd-random", "--pairs", "-3"), "argument --pairs: must be an integer of at least 1"),
    (("station", "--bogus"), None),  # argparse's top parser finds these
])
def test_bad_bench_arguments_are_one_line(args, says, capsys):
    with pytest.raises(SystemExit) as exit_:  # in-process: argparse answers before any run
        cli.main(["bench", *args])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err  # one line, no usage block
    assert err.startswith(f"rearrange-drake bench {args[0]}: error: {says}" if says
                          else "rearrange-drake: error: unrecognized arguments: --bogus")


def _subcommands(parser) -> dict:
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return action.choices


def _help(capsys, *args) -> str:
    with pytest.raises(SystemExit) as exit_:
        cli.main([*args, "--help"])
    assert exit_.value.code == 0
    return capsys.readouterr().out


def test_every_bench_help_describes_it_and_shows_defaults(capsys):
    listing = _help(capsys, "bench")
    for name in bench.BENCHMARKS:  # the list names every benchmark with what it measures
        assert re.search(rf"^  {re.escape(name)} +{re.escape(bench.summary(name))}$",
                         listing, re.M), name
    for name in bench.BENCHMARKS:
        text = _help(capsys, "bench", name)
        assert bench.summary(name) in " ".join(text.split())
        assert "(default: " in text and "--quiet" in text
    benches = _subcommands(_subcommands(cli._parser())["bench"])
    for name, parser in benches.items():  # every option says what it does
        assert all(action.help for action in parser._actions), name
    assert "--tables TABLES       random tables per arm setup (default: 20)" in \
        _help(capsys, "bench", "e2e")
    batch = " ".join(_help(capsys, "batch").split())  # the batch command, every option
    for words in ("--random-tables SETUP[,SETUP]", "--seeds A-B", "--objects MIN-MAX",
                  "--grid KEY=V1,V2", "--engine {local,ray}", "--address auto|HOST:PORT",
                  "--jobs JOBS", "--out DIR", "--resume", "--retries RETRIES", "--keep",
                  "results.jsonl", "(default: out/batch)"):
        assert words in batch, words
    assert all(a.help for a in _subcommands(cli._parser())["batch"]._actions)


def _replay_commands(html: str) -> list[bytes]:
    """The msgpack commands a Meshcat static page replays (base64 data: URLs)."""
    return [base64.b64decode(m) for m in
            re.findall(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"\)',
                       html)]


@pytest.mark.slow
def test_replay_page_opens_looking_down_at_the_table(tmp_path):
    """The page holds Drake's SetCameraPose: the camera placed at REPLAY_CAMERA (Drake's
    world, z up), about 45 degrees above the table, and looking at its centre."""
    out = tmp_path / "out"
    assert _cli("run", str(SCENARIOS[0]), "--out", str(out), "--quiet",
                "--set", "simulation.max_duration=0.1").returncode == 3
    commands = _replay_commands((out / "replay.html").read_text())
    camera = [c for c in commands if b"/Cameras/default/rotated/<object>" in c and
              b"position" in c]
    assert camera, "no camera position in the replay page"
    target = [c for c in commands if b"set_target" in c]
    assert target, "no camera target in the replay page"
    # three.js is y up: Drake's (x, y, z) is (x, z, -y) there.
    three = lambda p: b"".join(b"\xcb" + struct.pack(">d", v) for v in (p[0], p[2], -p[1]))
    assert three(REPLAY_CAMERA) in camera[-1]
    assert three(REPLAY_TARGET) in target[-1]
    offset = REPLAY_CAMERA - REPLAY_TARGET
    elevation = math.degrees(math.atan2(offset[2], math.hypot(offset[0], offset[1])))
    assert elevation == pytest.approx(45, abs=5)
    assert REPLAY_TARGET[2] == pytest.approx(TABLE_HEIGHT)  # the table top's centre
    assert math.hypot(*REPLAY_TARGET[:2]) < 0.05


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def _chromium(tmp_path, url: str, *flags) -> subprocess.CompletedProcess:
    # No network: a page must bring its own scripts, styles and images.
    return subprocess.run(
        [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-quic", f"--user-data-dir={tmp_path / 'profile'}",
         "--proxy-server=127.0.0.1:9", "--virtual-time-budget=8000", *flags, url],
        capture_output=True, text=True, timeout=120)


@pytest.mark.skipif(CHROMIUM is None, reason="needs Debian's chromium (.ci/run installs it)")
@pytest.mark.slow
def test_replay_and_report_pages_load_offline_in_headless_chromium(tmp_path):
    out = tmp_path / "out"
    assert _cli("run", str(SCENARIOS[0]), "--out", str(out), "--quiet",
                "--set", "simulation.max_duration=0.1").returncode == 3
    result = _chromium(tmp_path, (out / "replay.html").as_uri(), "--dump-dom")
    assert 'data-engine="three.js' in result.stdout, result.stderr[-2000:]
    report = json.loads((out / "report.json").read_text())
    dom = _chromium(tmp_path, (out / "report.html").as_uri(), "--dump-dom").stdout
    figures = [f for f in report["files"] if f.endswith(".png")]
    # Every figure decoded (the page counts the images with a width once loaded) ...
    assert f'data-images-loaded="{len(figures)}"' in dom, dom[:500]
    # ... the table holds a row per object, with its status ...
    table = dom.split('<table id="objects">')[1].split("</table>")[0]
    assert table.count("<tr>") == 1 + len(report["objects"])
    for obj in report["objects"]:
        assert f"<td>{obj['name']}</td>" in table
    assert "time ran out before a goal was imagined" in table
    # ... the ending, the timeline, the stage timings and a link to the replay.
    assert "ended: time_limit" in dom and 'id="timeline"' in dom and 'id="stages"' in dom
    assert 'href="replay.html"' in dom
