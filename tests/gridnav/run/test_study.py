"""The run skeleton (:mod:`gridnav.run.study`): the fingerprint from the settings' declared run fields, the one-call
start, the refusal of another run's record on ``--resume``, and the one record layout."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import ClassVar

import pytest
import torch

from agents.models import ModelRef
from gridnav.cli.settings import StudySettings
from gridnav.run import study
from gridnav.run.study import DIGESTS_KEY, FINGERPRINT_KEY, RECORD_DIGEST_KEY, RECORD_LAYOUT, Study
from gridnav.studies.defence import DefenceConfig
from gridnav.studies.experiment import ReproduceConfig
from gridnav.studies.leaderboard import LeaderboardConfig
from gridnav.studies.quality import QualityConfig
from gridnav.studies.robustness import RobustnessConfig
from gridnav.studies.sweep import SweepConfig

STUDY_SETTINGS = (ReproduceConfig, SweepConfig, RobustnessConfig, LeaderboardConfig, QualityConfig, DefenceConfig)


@dataclass
class ToySettings(StudySettings):
    """A study's settings: two fields of its identity and three run fields."""

    RUN_FIELDS: ClassVar[tuple[str, ...]] = ("out_dir", "workers", "progress")

    seed: int = 0
    sizes: tuple[int, ...] = (8, 16)
    out_dir: str = "out"
    workers: int = 1
    progress: bool = True
    validated: ClassVar[int] = 0

    def validate(self) -> None:
        if self.seed < 0:
            raise ValueError("seed must be at least 0")
        type(self).validated += 1


TOY = Study("toy", ("results.json",), sealed=True)


@pytest.mark.parametrize("settings", STUDY_SETTINGS, ids=lambda c: c.__name__)
def test_the_fingerprint_leaves_out_exactly_the_declared_run_fields(settings):
    names = {f.name for f in dataclasses.fields(settings)}
    assert settings.RUN_FIELDS and set(settings.RUN_FIELDS) <= names  # each names a field
    assert set(settings.identity_fields()) == names - set(settings.RUN_FIELDS)
    assert set(settings().identity()) == names - set(settings.RUN_FIELDS)
    assert settings.OUT_FIELD in settings.RUN_FIELDS


def test_where_and_how_a_run_goes_is_not_part_of_its_identity():
    for settings, fields in ((ReproduceConfig, ("out_dir", "workers", "ray_address", "progress", "figures")),
                             (RobustnessConfig, ("out_dir", "workers", "ray_address", "threads", "figure")),
                             (LeaderboardConfig, ("out_dir", "workers", "ray_address", "threads", "figure"))):
        assert set(fields) <= set(settings.RUN_FIELDS)
        assert "shard_maps" not in settings.RUN_FIELDS  # it decides the shard files a resumed run reads


def test_the_fingerprint_is_the_identity_the_model_digests_and_the_extra(tmp_path):
    model = tmp_path / "vin.pt"
    torch.save({"weights": torch.zeros(2)}, model)  # a torch file: the door reads no more than its zip directory
    ref = ModelRef("vin", 8, path=str(model))
    fingerprint = TOY.fingerprint(ToySettings(seed=3, out_dir="a", workers=4), {"checkpoint": ref}, {"grain": 5})
    assert fingerprint == {"seed": 3, "sizes": [8, 16], "checkpoint_sha256": ref.digest, "grain": 5}
    assert fingerprint == TOY.fingerprint(ToySettings(seed=3, out_dir="b", workers=1, progress=False),
                                          {"checkpoint": ref}, {"grain": 5})
    with pytest.raises(ValueError, match="twice"):
        TOY.fingerprint(ToySettings(), extra={"seed": 1})


def test_start_validates_checks_the_outputs_once_and_fingerprints_before_it_opens(tmp_path, monkeypatch):
    calls = []
    check = Study.check_outputs
    monkeypatch.setattr(Study, "check_outputs", lambda self, out: calls.append(("check", out)) or check(self, out))
    fingerprint = Study.fingerprint
    monkeypatch.setattr(Study, "fingerprint", lambda self, *a: calls.append(("fingerprint",)) or fingerprint(self, *a))
    ToySettings.validated = 0
    with TOY.start(ToySettings(out_dir=str(tmp_path)), resume=False) as run:
        assert run.out == tmp_path and run.identity == {"seed": 0, "sizes": [8, 16]}
    assert calls == [("check", str(tmp_path)), ("fingerprint",)] and ToySettings.validated == 1
    calls.clear()
    with pytest.raises(ValueError, match="seed"):  # settings are validated before anything else
        with TOY.start(ToySettings(seed=-1, out_dir=str(tmp_path))):
            pass
    assert calls == []


def test_start_names_the_models_once_the_settings_are_valid(tmp_path):
    named = []
    with pytest.raises(ValueError, match="seed"):
        with TOY.start(ToySettings(seed=-1, out_dir=str(tmp_path)), models=lambda: named.append(1) or {}):
            pass
    assert named == []


def test_resume_refuses_a_changed_identity_field_naming_it_and_takes_changed_run_fields(tmp_path):
    with TOY.start(ToySettings(seed=1, out_dir=str(tmp_path)), fresh={"done": [1]}):
        pass
    with pytest.raises(ValueError, match=r"other settings: seed \(saved 1, now 2\)"):
        with TOY.start(ToySettings(seed=2, out_dir=str(tmp_path)), resume=True):
            pass
    with TOY.start(ToySettings(seed=1, out_dir=str(tmp_path), workers=8, progress=False), resume=True) as run:
        assert run.resume and run.saved == {"done": [1]}


def test_resume_refuses_another_model_file_naming_its_setting(tmp_path):
    model = tmp_path / "vin.pt"
    torch.save({"weights": torch.zeros(2)}, model)  # a torch file: the door reads no more than its zip directory
    out = tmp_path / "out"
    models = {"checkpoint": ModelRef("vin", 8, path=str(model))}
    with TOY.start(ToySettings(out_dir=str(out)), models=models, fresh={}):
        pass
    torch.save({"weights": torch.ones(2)}, model)  # another file at the same path
    with pytest.raises(ValueError, match="checkpoint_sha256"):
        with TOY.start(ToySettings(out_dir=str(out)), models=models, resume=True):
            pass


def test_a_record_without_a_fingerprint_is_refused_on_resume(tmp_path):
    (tmp_path / study.PROGRESS_FILE).write_text(json.dumps({"seed": 0, "sizes": [8, 16]}))  # an older layout
    with pytest.raises(ValueError, match="seed \\(saved 'missing', now 0\\)"):
        with TOY.start(ToySettings(out_dir=str(tmp_path)), resume=True):
            pass


def test_every_record_has_one_layout(tmp_path):
    assert RECORD_LAYOUT == (FINGERPRINT_KEY, "...", DIGESTS_KEY, RECORD_DIGEST_KEY)
    with TOY.start(ToySettings(out_dir=str(tmp_path)), fresh={"units": {}}) as run:
        run.write_file(tmp_path / "shard.npz", b"bytes")
        run.write_record({"units": {"a": 1}})
    record = json.loads((tmp_path / study.PROGRESS_FILE).read_text())
    assert set(record) == {FINGERPRINT_KEY, "units", DIGESTS_KEY, RECORD_DIGEST_KEY}
    assert record[FINGERPRINT_KEY] == {"seed": 0, "sizes": [8, 16]} and record["units"] == {"a": 1}
    assert set(record[DIGESTS_KEY]) == {"shard.npz"} and record[RECORD_DIGEST_KEY] == study.record_digest(record)
    # a study whose record is its results file, and one unsealed, write the same layout
    for one in (Study("one", is_dir=False, sealed=True, record=None), Study("plain", ("x.json",))):
        out = tmp_path / "one.json" if not one.is_dir else tmp_path / "plain"
        with one.start(ToySettings(out_dir=str(out)), fresh={"rows": {}}) as run:
            pass
        saved = json.loads(run.record.read_text())
        extra = {DIGESTS_KEY, RECORD_DIGEST_KEY} if one.sealed else set()
        assert set(saved) == {FINGERPRINT_KEY, "rows", *extra} and saved[FINGERPRINT_KEY] == run.identity
