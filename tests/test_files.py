"""tprl.files: staged result folders (what a killed run leaves, the next run removes)."""

from __future__ import annotations

import subprocess
import sys

from tprl.files import remove_dead_stages, staged_folder


def _dead_pid() -> int:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def test_a_run_into_a_folder_removes_the_stages_of_dead_runs_only(tmp_path):
    dead = tmp_path / f".partial-{_dead_pid()}"
    (dead / "half").mkdir(parents=True)
    (dead / "half" / "report.json").write_text("{")
    alive = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        running = tmp_path / f".partial-{alive.pid}"
        running.mkdir()
        other = tmp_path / ".partial-notapid"
        other.mkdir()
        with staged_folder(tmp_path) as stage:
            stage.path("report.json").write_text("{}")
        assert not dead.exists()
        assert running.is_dir() and other.is_dir()  # a run writing now, and a folder that is not a stage
        assert (tmp_path / "report.json").read_text() == "{}"
        assert remove_dead_stages(tmp_path) == []
    finally:
        alive.kill()
        alive.wait()
    assert remove_dead_stages(tmp_path) == [running]
