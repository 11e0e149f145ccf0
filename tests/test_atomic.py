"""Crash-safe writes: a failed write leaves the old file and no temporary behind."""

from __future__ import annotations

import pytest

from uwloc.atomic import atomic_path, atomic_write_bytes, atomic_write_text


def test_write_replaces_and_leaves_no_temporaries(tmp_path):
    target = tmp_path / "sub" / "a.json"
    atomic_write_text(target, "one")
    atomic_write_bytes(target, b"two")
    assert target.read_bytes() == b"two"
    assert sorted(p.name for p in target.parent.iterdir()) == ["a.json"]


def test_a_failing_writer_keeps_the_old_file(tmp_path):
    target = tmp_path / "a.bin"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("killed mid-write")
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.bin"]


def test_temporary_names_are_unique_and_keep_the_suffix(tmp_path):
    target = tmp_path / "fig.png"
    with atomic_path(target, suffix=".png") as t1, atomic_path(target, suffix=".png") as t2:
        assert t1 != t2 and t1.suffix == ".png" and t1.parent == tmp_path
        t1.write_bytes(b"1")
        t2.write_bytes(b"2")
    assert target.read_bytes() == b"1"  # the outer block finishes last: last rename wins


def test_files_get_the_usual_permissions_not_a_temporary_file_s(tmp_path):
    import os

    umask = os.umask(0)
    os.umask(umask)
    target = tmp_path / "policy.json"
    atomic_write_text(target, "{}")
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask
