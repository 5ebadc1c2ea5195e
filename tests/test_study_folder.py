"""A study's folder holds one study: what it ran (its settings, its worlds' resolved scenarios
and calendars), not its file's text. A comment resumes it; an edited world is another study."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
from conftest import LOCKDOWN

from minisim.studies.robustness.file import parse_study
from minisim.studies.robustness.study import MANIFEST, StudyFolderError, prepare, study_digest

STUDY = """name = "folder"
learners = ["q_learning"]
seeds = 2
households = 2
duration = "2h"
checkpoints = "1h"
[[world]]
name = "home"
scenario = "home.toml"
[grid]
"perception.user.miss_rate" = [0, 0.3]
"""


@pytest.fixture
def home(tmp_path: Path) -> Path:
    (tmp_path / "home.toml").write_text(f'extends = "{LOCKDOWN.as_posix()}"\n')
    path = tmp_path / "folder.toml"
    path.write_text(STUDY)
    return path


def _study(path: Path):
    return parse_study(path.read_text(), path)


def test_a_comment_keeps_the_study_and_its_folder(home, tmp_path):
    out = tmp_path / "out"
    prepare(_study(home), out)
    first = study_digest(_study(home))
    home.write_text(
        "# my notes\n" + STUDY.replace("\n[grid]", "\n\n[grid]  # the axes") + "# more\n"
    )
    assert study_digest(_study(home)) == first
    prepare(_study(home), out)  # a resume, not a refusal


def test_an_edited_world_scenario_is_another_study_and_is_refused(home, tmp_path):
    out = tmp_path / "out"
    prepare(_study(home), out)
    before = (out / MANIFEST).read_bytes()
    (tmp_path / "home.toml").write_text(
        f'extends = "{LOCKDOWN.as_posix()}"\n[perception.music]\nmiss_rate = 0.2\n'
    )
    with pytest.raises(StudyFolderError, match="another version of its file or of its worlds'"):
        prepare(_study(home), out)
    assert (out / MANIFEST).read_bytes() == before  # the folder is as it was
    home.write_text(STUDY.replace("seeds = 2", "seeds = 3"))  # a setting: another study too
    with pytest.raises(StudyFolderError, match="another version"):
        prepare(_study(home), tmp_path / "out")


def test_a_folder_of_an_earlier_minisim_resumes_while_its_text_is_unchanged(home, tmp_path):
    """Manifests once held a digest of the study file's text: such a folder goes on."""
    out = tmp_path / "out"
    out.mkdir()
    text_digest = hashlib.sha256(STUDY.encode()).hexdigest()[:16]
    manifest = {"name": "folder", "source": str(home), "digest": text_digest}
    (out / MANIFEST).write_text(json.dumps(manifest))
    prepare(_study(home), out)
    assert json.loads((out / MANIFEST).read_text())["digest"] == study_digest(_study(home))
