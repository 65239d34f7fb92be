"""A ROS user's build: both packages in a colcon workspace, built against the venv."""

import os
import shutil
import subprocess

from conftest import REPO, VENV_BIN


def test_colcon_workspace_builds_both_packages(tmp_path):
    venv = VENV_BIN.parent
    src = tmp_path / "src"
    src.mkdir()
    shutil.copytree(REPO / "msg_schemas", src / "platoon_msgs")
    pkg = src / "platoon_ros"
    pkg.mkdir()
    for name in ("setup.py", "package.xml", "resource", "platoon_ros", "config", "msg_schemas"):
        if (REPO / name).is_dir():
            shutil.copytree(REPO / name, pkg / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(REPO / name, pkg / name)
    (pkg / "msg_schemas" / "COLCON_IGNORE").touch()  # it is built as its own package
    env = dict(
        os.environ, PATH=f"{VENV_BIN}:{os.environ['PATH']}", CMAKE_PREFIX_PATH=str(venv), AMENT_PREFIX_PATH=str(venv)
    )
    build = subprocess.run(
        [
            str(VENV_BIN / "colcon"),
            "build",
            "--base-paths",
            "src",
            "--cmake-args",
            f"-DPython3_EXECUTABLE={VENV_BIN / 'python'}",
            "-DBUILD_TESTING=OFF",
        ],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    assert "Finished <<< platoon_msgs" in build.stdout and "Finished <<< platoon_ros" in build.stdout
    install = tmp_path / "install"
    script = (
        f". {install}/setup.sh && "
        "python -c 'import platoon_msgs.msg as m, platoon_ros as p; print(m.__file__); print(p.__file__)' && "
        f"{install}/platoon_ros/bin/platoon --help"
    )
    check = subprocess.run(["bash", "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert check.returncode == 0, check.stderr
    lines = check.stdout.splitlines()
    # both come from the workspace, not from the venv's own install
    assert lines[0].startswith(str(install / "platoon_msgs"))
    assert lines[1].startswith(str(install / "platoon_ros"))
    assert "usage: platoon" in check.stdout
    share = install / "platoon_ros" / "share"
    assert (share / "ament_index" / "resource_index" / "packages" / "platoon_ros").is_file()
    assert (share / "platoon_ros" / "config" / "paper" / "sim1_1_povm_a0p8.yaml").is_file()
