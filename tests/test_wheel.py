"""The package as a user of a released wheel gets it: built from the source, installed in a
fresh virtual environment, run from another folder. The fresh environment takes its
dependencies (Drake, numpy, ...) from this one through a .pth file, so what is tested is the
wheel's own contents, quickly."""

import re
import shutil
import site
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "rearrange_drake"


def _source_copy(dest: Path) -> Path:
    """The files a build reads (pyproject, README, the package), without build leftovers."""
    dest.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, dest / name)
    shutil.copytree(PACKAGE, dest / "rearrange_drake",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    return dest


@pytest.mark.slow
def test_the_wheel_holds_its_data_and_runs_a_scenario_from_another_folder(tmp_path):
    source = _source_copy(tmp_path / "src")
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                            "--no-build-isolation", "-w", str(tmp_path / "dist"), str(source)],
                           capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stderr[-3000:]
    (wheel,) = (tmp_path / "dist").glob("rearrange_drake-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    # Every file the package holds besides Python is package data the wheel must carry
    # (prompts.yaml and backgrounds/table.png were missing: `run` was a traceback).
    data = {p.relative_to(ROOT).as_posix() for p in PACKAGE.rglob("*")
            if p.is_file() and p.suffix not in (".py", ".pyc") and "__pycache__" not in p.parts}
    assert data and not data - names, sorted(data - names)
    assert "rearrange_drake/imagination/data/prompts.yaml" in names
    assert "rearrange_drake/report.schema.json" in names

    venv = tmp_path / "venv"
    made = subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)],
                          capture_output=True, text=True, timeout=120)
    assert made.returncode == 0, made.stderr
    python = venv / "bin" / "python"
    fresh_site = Path(subprocess.run(
        [str(python), "-c", "import site; print(site.getsitepackages()[0])"],
        capture_output=True, text=True, check=True).stdout.strip())
    # Dependencies from this environment, after the fresh one's own site-packages (a .pth
    # in a folder added this way is not read: this environment's editable install of the
    # package stays out).
    (fresh_site / "deps.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    install = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install",
                              "--no-deps", "--no-index", str(wheel)],
                             capture_output=True, text=True, timeout=300)
    assert install.returncode == 0, install.stderr[-3000:]

    work = tmp_path / "elsewhere"
    work.mkdir()
    # A scenario file of one's own: the README's, word for word.
    readme = (ROOT / "README.md").read_text()
    (work / "my_table.yaml").write_text(
        re.search(r"```yaml\n(# my_table.yaml\n.*?)```", readme, re.S).group(1))
    env = {"PATH": f"{venv / 'bin'}:/usr/bin:/bin", "HOME": str(tmp_path)}  # no PYTHONPATH
    where = subprocess.run([str(python), "-c", "import rearrange_drake; "
                            "print(rearrange_drake.__file__)"], capture_output=True, text=True,
                           cwd=work, env=env, timeout=120)
    assert where.stdout.strip().startswith(str(fresh_site)), where
    run = subprocess.run([str(venv / "bin" / "rearrange-drake"), "run", "my_table.yaml",
                          "--quiet", "--set", "simulation.max_duration=3"],
                         capture_output=True, text=True, cwd=work, env=env, timeout=600)
    # The first look and an imagined goal within 3 s, the cap: an honest time_limit, exit 3.
    assert run.returncode == 3, run.stderr[-3000:]
    assert "Traceback" not in run.stderr
    out = work / "out" / "my_table"
    assert "ended: time_limit" in run.stdout and (out / "report.json").is_file()
    assert {"report.html", "imagined.png", "final.png", "replay.html"} <= \
        {p.name for p in out.iterdir()}
