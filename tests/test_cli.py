"""The `rearrange-drake` command end to end: run writes its three files; bench writes JSON."""

import json
import shutil
import subprocess
import sys

import cv2
import pytest

from conftest import SCENARIOS


def _cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "rearrange_drake", *args], capture_output=True,
                          text=True, timeout=timeout)


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_run_writes_report_image_and_replay(path, tmp_path):
    out = tmp_path / "out"
    result = _cli("run", str(path), "--out", str(out), "--set", "simulation.duration=0.3")
    assert result.returncode == 0, result.stderr
    assert "[simulate] t =  0.30 / 0.30 s" in result.stderr  # progress on stderr
    assert str(out / "report.json") in result.stdout  # the summary says where the files are
    report = json.loads((out / "report.json").read_text())
    assert report["sim_time_s"] == pytest.approx(0.3)
    for robot in report["robots"]:  # per arm, what it did (nothing yet at 0.3 s)
        assert f"{robot['name']} ({robot['kind']}): 0 move(s), 0.0 s moving" in result.stdout
    assert {"initial.png", "final.png", "paths.png", "replay.html", "report.json"} <= \
        set(report["files"])
    assert all((out / f).exists() for f in report["files"])
    assert len(report["objects"]) >= 4
    for obj in report["objects"]:  # nothing moves while the arms hold home
        assert obj["final"]["xyz"] == pytest.approx(obj["initial"]["xyz"], abs=1e-3)
    image = cv2.imread(str(out / "initial.png"))
    assert image.shape == (480, 640, 3)
    html = (out / "replay.html").read_text()
    assert "<html" in html.lower() and "http://" not in html.split("<script")[0]
    assert not list(tmp_path.glob(".partial-*"))  # no staging folder left behind


def test_run_without_replay(tmp_path):
    out = tmp_path / "out"
    result = _cli("run", str(SCENARIOS[0]), "--out", str(out), "--quiet",
                  "--set", "simulation.duration=0.1", "--set", "outputs.replay=false")
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""
    names = {p.name for p in out.iterdir()}
    assert "replay.html" not in names and {"initial.png", "report.json"} <= names


def test_bench_station_runs_and_writes_the_common_shape(tmp_path):
    path = tmp_path / "station.json"
    result = _cli("bench", "station", "--json", str(path), "--repeats", "1", "--duration", "0.2")
    assert result.returncode == 0, result.stderr
    assert "realtime_factor" in result.stdout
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


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.mark.skipif(CHROMIUM is None, reason="needs Debian's chromium (.ci/run installs it)")
def test_replay_page_loads_offline_in_headless_chromium(tmp_path):
    out = tmp_path / "out"
    assert _cli("run", str(SCENARIOS[0]), "--out", str(out), "--quiet",
                "--set", "simulation.duration=0.1").returncode == 0
    # No network: the page must bring its own three.js and scene.
    result = subprocess.run(
        [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-quic", f"--user-data-dir={tmp_path / 'profile'}",
         "--proxy-server=127.0.0.1:9", "--virtual-time-budget=8000", "--dump-dom",
         (out / "replay.html").as_uri()], capture_output=True, text=True, timeout=120)
    assert 'data-engine="three.js' in result.stdout, result.stderr[-2000:]
