"""A claim on an output (minisim.runner.outputs.claim) makes the folders its lock files need;
a command that then writes nothing (a cluster it cannot reach, an error) leaves none behind."""

from __future__ import annotations

from minisim.runner import outputs


def test_folders_made_for_a_claim_are_removed_when_left_empty(tmp_path):
    deep = tmp_path / "a" / "b" / "out.json"
    with outputs.claim([deep]):
        assert (tmp_path / "a" / "b").is_dir()
    assert not (tmp_path / "a").exists()  # nothing was written: no empty folders stay


def test_a_folder_that_holds_an_output_or_was_there_before_stays(tmp_path):
    kept = tmp_path / "kept"
    with outputs.claim([kept / "x" / "out.json"]):
        (kept / "x" / "out.json").write_text("{}")
    assert (kept / "x" / "out.json").read_text() == "{}"
    mine = tmp_path / "mine"
    mine.mkdir()
    with outputs.claim([mine / "out.json"]):
        pass
    assert mine.is_dir()  # the user's (empty) folder is never removed
