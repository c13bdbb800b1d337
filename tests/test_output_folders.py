"""Output folders: --out creates a folder or replaces an earlier vrbopt result, and nothing else;
nothing is ever written beside it; cleanup removes only what vrbopt can prove it created."""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import sys

import pytest
from conftest import PROBLEMS

from vrbopt.cli import main
from vrbopt.outputs import files as output_files
from vrbopt.outputs.files import MANIFEST, STAGING_MARK, start_writeback, verify_folder

SPEC = PROBLEMS / "two_vehicle.yaml"
COMMANDS = {
    "solve": ["solve", str(SPEC), "--workers", "1"],
    "export": ["export", str(SPEC), "--format", "skybrush", "--workers", "1"],
    "compare": ["compare", str(SPEC), "--no-figures", "--methods", "straight"],
    "simulate": ["simulate", str(SPEC), "--control-rate", "100", "--workers", "1"],
}


def snapshot(folder):
    """Every entry below ``folder`` with its bytes (files) or None (folders), and mtimes."""
    out = {}
    for root, dirs, files in os.walk(folder):
        for d in dirs:
            p = os.path.join(root, d)
            out[os.path.relpath(p, folder)] = (None, os.stat(p).st_mtime_ns)
        for f in files:
            p = os.path.join(root, f)
            with open(p, "rb") as fh:
                out[os.path.relpath(p, folder)] = (fh.read(), os.stat(p).st_mtime_ns)
    return out


def beside(out):
    """What a run left next to its output folder."""
    return sorted(p.name for p in out.parent.iterdir() if p.name != out.name and p.name.startswith(f".{out.name}"))


@pytest.mark.parametrize("command", list(COMMANDS))
def test_a_folder_with_user_files_is_never_touched(command, tmp_path, capsys):
    out = tmp_path / "mydata"
    (out / "figs").mkdir(parents=True)
    (out / "thesis.tex").write_text("\\chapter{Results}")
    (out / "figs" / "a.png").write_bytes(b"png")
    before = snapshot(out)
    code = main([*COMMANDS[command], "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "thesis.tex" in err and "figs/" in err and "--force" in err and len(err.splitlines()) == 2
    assert snapshot(out) == before and beside(out) == []


def test_force_replaces_and_an_earlier_result_is_replaced_without_it(tmp_path, capsys):
    out = tmp_path / "mydata"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert main([*COMMANDS["solve"], "--out", str(out), "--force"]) == 0
    assert not (out / "notes.txt").exists() and verify_folder(out) == []
    # an earlier result (every entry listed in its manifest) is replaced by any command, no --force
    assert main([*COMMANDS["export"], "--out", str(out)]) == 0
    assert (out / "show.skyc").exists() and not (out / "setpoints.csv").exists() and verify_folder(out) == []
    assert beside(out) == []
    capsys.readouterr()


def test_a_changed_or_extended_result_is_refused(tmp_path, capsys):
    out = tmp_path / "res"
    assert main([*COMMANDS["solve"], "--out", str(out)]) == 0
    with open(out / "plan.json", "a") as f:
        f.write(" ")  # the user edited it
    assert main([*COMMANDS["solve"], "--out", str(out)]) == 2
    assert "plan.json (changed)" in capsys.readouterr().err
    assert main([*COMMANDS["solve"], "--out", str(out), "--force"]) == 0
    (out / "extra.csv").write_text("1,2")
    assert main([*COMMANDS["solve"], "--out", str(out)]) == 2
    assert "extra.csv" in capsys.readouterr().err


def test_the_working_folder_and_the_specs_folder_are_refused(tmp_path, monkeypatch, capsys):
    work = tmp_path / "work"
    work.mkdir()
    spec = work / "show.yaml"
    shutil.copy(SPEC, spec)
    monkeypatch.chdir(work)
    before = snapshot(work)
    for out in (".", str(work), str(tmp_path), "..", "/"):  # the working folder and its ancestors
        assert main(["solve", str(spec), "--out", out, "--force"]) == 2
        assert "working folder" in capsys.readouterr().err
    other = tmp_path / "elsewhere"
    other.mkdir()
    monkeypatch.chdir(other)
    assert main(["solve", str(spec), "--out", str(work), "--force"]) == 2
    assert "the folder of" in capsys.readouterr().err
    assert snapshot(work) == before


def test_user_folders_that_look_like_staging_survive(tmp_path, capsys):
    out = tmp_path / "show"
    keep = [tmp_path / ".show.tmp-keep", tmp_path / ".show.vrbopt-keep", tmp_path / ".show.vrbopt-0123456789ab"]
    for k in keep:  # the last has our exact name pattern but no marker: not proved ours
        k.mkdir()
        (k / "data.txt").write_text("keep me")
    assert main([*COMMANDS["solve"], "--out", str(out)]) == 0
    assert all((k / "data.txt").read_text() == "keep me" for k in keep)
    capsys.readouterr()


def _fake_staging(parent, name, token, locked):
    """A staging area as a run of ``name`` makes it; returns the marker's fd when ``locked``."""
    area = parent / f".{name}.vrbopt-{token}"
    (area / "result").mkdir(parents=True)
    (area / "result" / "half.csv").write_text("1,2,")
    fd = os.open(area / STAGING_MARK, os.O_RDWR | os.O_CREAT)
    os.write(fd, json.dumps({"vrbopt": "staging", "target": name, "pid": 1, "started_ns": 1,
                             "token": token}).encode())
    if locked:
        fcntl.flock(fd, fcntl.LOCK_EX)
        return area, fd
    os.close(fd)
    return area, None


def test_stale_staging_is_removed_and_a_live_one_refuses_the_run(tmp_path, capsys):
    out = tmp_path / "show"
    stale, _ = _fake_staging(tmp_path, "show", "aaaaaaaaaaaa", locked=False)  # a killed run's
    assert main([*COMMANDS["solve"], "--out", str(out)]) == 0
    assert not stale.exists() and beside(out) == []
    live, fd = _fake_staging(tmp_path, "show", "bbbbbbbbbbbb", locked=True)  # a run writing now
    try:
        assert main([*COMMANDS["solve"], "--out", str(out)]) == 2
        assert "another vrbopt run is writing" in capsys.readouterr().err
        assert live.exists() and (live / "result" / "half.csv").exists()
        # a glob-like name never reaches another target's staging area
        assert main([*COMMANDS["solve"], "--out", str(tmp_path / "s*")]) == 0
        assert live.exists()
    finally:
        os.close(fd)
    # a staging area of another target with the same prefix is not ours either
    other, _ = _fake_staging(tmp_path, "showcase", "cccccccccccc", locked=False)
    assert main([*COMMANDS["solve"], "--out", str(out)]) == 0
    assert other.exists()
    capsys.readouterr()


def test_a_symlinked_out_publishes_at_its_target_and_shares_its_lock(tmp_path, capsys):
    real = tmp_path / "real"
    link = tmp_path / "link"
    link.symlink_to(real, target_is_directory=True)
    assert main([*COMMANDS["solve"], "--out", str(link)]) == 0
    assert link.is_symlink() and verify_folder(real) == [] and (link / "plan.json").exists()
    assert beside(real) == [] and beside(link) == []
    _, fd = _fake_staging(tmp_path, "real", "dddddddddddd", locked=True)
    try:  # a run into the target is seen by a run through the link
        assert main([*COMMANDS["solve"], "--out", str(link)]) == 2
        assert "another vrbopt run" in capsys.readouterr().err
    finally:
        os.close(fd)


def test_a_failed_run_leaves_nothing_anywhere(tmp_path, capsys):
    out = tmp_path / "out"
    bad = tmp_path / "bad.yaml"
    bad.write_text(SPEC.read_text().replace("clearance_m: 0.1", "clearance_m: -1"))
    assert main(["solve", str(bad), "--out", str(out)]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml"]
    capsys.readouterr()


def test_a_written_range_is_handed_to_the_disk_where_the_system_can(tmp_path):
    """start_writeback asks Linux to write a range now (sync_file_range), says whether it was
    taken, and refuses a bad descriptor without raising; the file is unchanged by it."""
    data = os.urandom(1 << 20)
    with open(tmp_path / "part", "wb") as f:
        f.write(data)
        f.flush()
        assert start_writeback(f.fileno(), 0, len(data)) == sys.platform.startswith("linux")
    assert not start_writeback(-1, 0, len(data))
    assert (tmp_path / "part").read_bytes() == data


def test_a_big_file_is_handed_to_the_disk_part_by_part(tmp_path, monkeypatch):
    """write_atomic hands every WRITEBACK_BYTES written to the disk, in order and without gaps,
    and the file is exactly its parts."""
    handed = []
    monkeypatch.setattr(output_files, "WRITEBACK_BYTES", 1000)
    monkeypatch.setattr(output_files, "start_writeback", lambda fd, offset, length: handed.append((offset, length)))
    parts = [b"a" * 600, "b" * 700, b"c" * 2500, b"d" * 10]
    output_files.write_atomic(tmp_path / "big", parts)
    assert handed == [(0, 1300), (1300, 2500)]
    assert (tmp_path / "big").read_bytes() == b"a" * 600 + b"b" * 700 + b"c" * 2500 + b"d" * 10


def test_the_manifest_takes_a_written_files_digest_while_it_is_unchanged(tmp_path):
    """A file write_atomic wrote is not read again for the manifest (its digest was taken as it was
    written) unless it changed since; verification reads every file whatever was remembered."""
    import hashlib

    path = output_files.write_atomic(tmp_path / "table.csv", [b"t_s,x\n", "0,1\n"])
    expected = {"bytes": 10, "sha256": hashlib.sha256(b"t_s,x\n0,1\n").hexdigest()}
    st = path.stat()
    key = (st.st_dev, st.st_ino)
    assert output_files._WRITTEN[key][1] == expected
    assert output_files.manifest(tmp_path)["files"]["table.csv"] == expected
    (tmp_path / MANIFEST).write_text(json.dumps(output_files.manifest(tmp_path)))
    # a remembered digest that is not the file's: the manifest would take it, verification does not
    output_files._WRITTEN[key] = (output_files._WRITTEN[key][0], {"bytes": 10, "sha256": "0" * 64})
    assert output_files.manifest(tmp_path)["files"]["table.csv"]["sha256"] == "0" * 64
    assert verify_folder(tmp_path) == []
    # the same inode, size and times at another path (an inode number freed and given again): read
    identity = output_files._WRITTEN[key][0]
    output_files._WRITTEN[key] = ((identity[0] + ".gone",) + identity[1:], {"bytes": 10, "sha256": "0" * 64})
    assert output_files.manifest(tmp_path)["files"]["table.csv"] == expected
    with open(path, "ab") as f:  # changed since: read again
        f.write(b"1,2\n")
    assert output_files.manifest(tmp_path)["files"]["table.csv"] == {
        "bytes": 14, "sha256": hashlib.sha256(b"t_s,x\n0,1\n1,2\n").hexdigest()}
