"""ProjectInputs: confined paths, missing files named by key, tracked dependencies."""

from __future__ import annotations

from pathlib import Path

import pytest

from mobilemap.errors import ConfigError, MissingInputError
from mobilemap.pipeline.cache import deps_key
from mobilemap.pipeline.inputs import ProjectInputs
from mobilemap.project import ProjectConfig, RawFiles, save_project


def _project(tmp_path: Path, **raw: str) -> Path:
    root = tmp_path / "p"
    (root / "raw").mkdir(parents=True)
    for rel in raw.values():
        if not rel.startswith(("/", "..")):
            (root / rel).write_bytes(b"x")
    cfg = ProjectConfig(gps_week=1580, raw=RawFiles(**raw), options={"sync": {"turn_periods": 1.0}})
    save_project(cfg, root)
    return root


def test_paths_outside_the_project_are_refused(tmp_path: Path) -> None:
    (tmp_path / "outside.nmea").write_bytes(b"$GP")
    for rel in ("/etc/hostname", "../outside.nmea"):
        root = _project(tmp_path / rel.replace("/", "_"), rtk=rel)
        with pytest.raises(ConfigError, match=r"\[raw\] rtk .*outside the project folder"):
            ProjectInputs.load(root)
    link = _project(tmp_path / "link", rtk="raw/rtk.nmea")
    (link / "raw" / "rtk.nmea").unlink()
    (link / "raw" / "rtk.nmea").symlink_to(tmp_path / "outside.nmea")
    with pytest.raises(ConfigError, match="outside"):
        ProjectInputs.load(link)
    assert ProjectInputs.load(link, allow_outside_paths=True).path("rtk").is_file()


def test_a_missing_file_is_named_with_its_key(tmp_path: Path) -> None:
    root = _project(tmp_path, rtk="raw/rtk.nmea")
    (root / "raw" / "rtk.nmea").unlink()
    with pytest.raises(MissingInputError, match=r"raw/rtk.nmea \(named by \[raw\] rtk"):
        ProjectInputs.load(root).path("rtk")


def test_tracked_dependencies_follow_every_edit(tmp_path: Path) -> None:
    root = _project(tmp_path, rtk="raw/rtk.nmea", ahrs="raw/ahrs.bin")
    inp = ProjectInputs.load(root)
    with inp.tracking() as deps:
        inp.path("rtk")
        inp.options("sync")
        inp.has("photo_times")
    assert set(deps) == {"file:rtk", "options:sync", "file:photo_times"}
    key = deps_key("sync", deps)

    def now() -> str:
        fresh = ProjectInputs.load(root)
        return deps_key("sync", {d: fresh.dep_value(d) for d in deps})

    assert now() == key
    (root / "raw" / "ahrs.bin").write_bytes(b"y")  # not handed to the stage: same key
    assert now() == key
    (root / "raw" / "rtk.nmea").write_bytes(b"y")
    k2 = now()
    assert k2 != key
    cfg = ProjectConfig(
        gps_week=1580,
        raw=RawFiles(rtk="raw/rtk.nmea", ahrs="raw/ahrs.bin", photo_times="raw/t.csv"),
        options={"sync": {"turn_periods": 1.0}},
    )
    (root / "raw" / "t.csv").write_text("file,t_pc_s\n")
    save_project(cfg, root)
    k3 = now()
    assert k3 != k2  # a photo_times file named later
    save_project(cfg.model_copy(update={"options": {"sync": {"turn_periods": 2.0}}}), root)
    assert now() != k3


@pytest.mark.parametrize("command", ["run", "calibrate", "sync", "trajectory"])
def test_every_project_command_confines_paths(tmp_path: Path, command: str) -> None:
    """Each command refuses a path outside the project before reading it (exit 1, key named);
    with --allow-outside-paths it goes on to read the file (here: garbage, another error)."""
    import subprocess
    import sys

    def mm(*args: str) -> subprocess.CompletedProcess[str]:
        cmd = [sys.executable, "-m", "mobilemap", *args]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=120)

    (tmp_path / "outside.nmea").write_bytes(b"$GP")
    root = _project(tmp_path, rtk="../outside.nmea", ahrs="raw/ahrs.bin")
    res = mm(command, str(root))
    assert res.returncode == 1
    assert "[raw] rtk" in res.stderr and "outside the project folder" in res.stderr
    res = mm(command, str(root), "--allow-outside-paths")
    assert res.returncode != 0 and "outside the project folder" not in res.stderr
    assert "Traceback" not in res.stderr
