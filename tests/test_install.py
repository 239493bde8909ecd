"""A regular (non-editable) install ships everything a run needs: the packaged data included."""

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_a_built_wheel_installed_in_a_fresh_venv_runs_a_trial_from_another_directory(tmp_path):
    src, dist = tmp_path / "src", tmp_path / "dist"
    # Build from a copy of what git tracks (a build leaves build/ and egg-info beside the sources).
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    for rel in filter(None, files.decode().split("\0")):
        if (ROOT / rel).is_file():
            (src / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / rel, src / rel)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--quiet",
                    "-w", str(dist), str(src)], check=True, cwd=tmp_path)
    wheel = next(dist.glob("omnilab-*.whl"))
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    # The dependencies come from this environment's site-packages as a plain path entry (a .pth
    # line is not a site directory, so this environment's editable omnilab is NOT picked up).
    purelib = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                  capture_output=True, text=True, check=True).stdout.strip())
    (purelib / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    # nothing but the install (a PYTHONPATH to a checkout with an editable install's egg-info would
    # make pip take the wheel's omnilab as installed already, and skip it)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    subprocess.run([str(py), "-m", "pip", "install", "--no-deps", "--no-index", "--quiet", str(wheel)], check=True,
                   env=env)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    where = subprocess.run([str(py), "-c", "import omnilab, omnilab.data; print(omnilab.__file__); "
                            "print(omnilab.data.path('methods', 'spa.yaml'))"],
                           capture_output=True, text=True, check=True, cwd=elsewhere, env=env).stdout.split()
    assert all(str(purelib) in w for w in where), where  # the installed copy, not the checkout
    done = subprocess.run([str(py), "-m", "omnilab", "challenge", "--seed", "3", "--set", "time_limit=3"],
                          capture_output=True, text=True, cwd=elsewhere, env=env)
    assert done.returncode == 0, done.stderr
    assert "outcome: " in done.stdout and "config_hash: " in done.stdout
    shown = subprocess.run([str(py), "-m", "omnilab", "config", "show", "--method", "dwa_apf"],
                           capture_output=True, text=True, check=True, cwd=elsewhere, env=env).stdout
    assert "predict_time: 3.0" in shown  # from the packaged dwa_apf.yaml
