"""The model registry (:mod:`agents.registry`, :mod:`agents.victims`): the shipped files, their digests, the
names of kinds, sizes, variants and victims, and the victim cache."""

from __future__ import annotations

import pytest

import attacks  # noqa: F401  (registers the shipped detectors)
from agents import registry
from agents.baselines import shipped_path
from agents.models import ModelRef, load_model
from agents.policy import PRETRAINED_VARIANTS, VINPolicy, shipped_vin_path
from agents.victims import VICTIM_CACHE_SIZE, clear_victims, load_victim
from attacks.detector import PRETRAINED_SIZES
from attacks.wrapper import resolve_victim
from gridnav.studies.quality import VICTIM_KINDS, parse_victim

SHIPPED = registry.shipped_models()

#: The sizes the GPPN and the reactive FCN ship for.
LEARNED_SIZES = {"fcn": (8, 16, 28), "gppn": (8, 16, 28)}


def test_every_shipped_file_is_listed_and_every_listed_file_exists_with_its_digest():
    listed = {m.path.resolve() for m in SHIPPED}
    on_disk = {p.resolve() for kind in ("vin", "detector") for p in registry.model_path(kind, 8).parent.iterdir()
               if p.suffix in (".pt", ".zip")}
    assert listed == on_disk
    for model in SHIPPED:
        assert model.path.is_file(), model
        assert registry.file_digest(model.path) == model.sha256, f"{model.path.name} changed without the registry"
        assert model.matches()


def test_every_kind_size_and_variant_resolves():
    assert registry.kinds() == ("a2c", "adversary", "detector", "dqn", "fcn", "gppn", "pair-detector", "ppo", "vin")
    assert PRETRAINED_VARIANTS == registry.VIN_VARIANTS == {
        "standard": (8, 16, 28), "robust": (28,), "v1": (28,), "robust_v1": (28,)}
    assert PRETRAINED_SIZES == registry.shipped_sizes("detector") == (8, 16, 28)
    assert {kind: registry.shipped_sizes(kind) for kind in LEARNED_SIZES} == LEARNED_SIZES
    assert registry.shipped_sizes("pair-detector") == (28,)
    assert registry.shipped_sizes("adversary") == (28,)
    assert len(SHIPPED) == 6 + 3 + 3 + 3 + len(LEARNED_SIZES["fcn"]) + len(LEARNED_SIZES["gppn"]) + 1 + 1
    for variant, sizes in PRETRAINED_VARIANTS.items():
        for size in sizes:
            assert shipped_vin_path(size, variant) == registry.shipped_model("vin", size, variant).path
    for kind in ("ppo", "dqn"):
        for size in (8, 16, 28):
            assert shipped_path(kind, size) == registry.shipped_model(kind, size).path
    assert registry.checkpoint_name("vin", 28, "robust_v1") == "vin_28x28_robust_v1.pt"
    assert registry.checkpoint_name("detector", 16) == "detector_16x16.pt"
    assert registry.checkpoint_name("a2c", 8) == "a2c_8x8.zip"
    assert registry.shipped_models("a2c") == () and registry.recorded_digest("a2c", 8) is None
    assert ModelRef("ppo", 8, path="x.zip").file.name == "x.zip"
    assert ModelRef("dqn", 8).digest == ModelRef("dqn", 8).recorded_digest == registry.recorded_digest("dqn", 8)


@pytest.mark.parametrize("call, message", [
    (lambda: registry.model_kind("sac"), r"model kind must be one of \['a2c', 'adversary', 'detector', 'dqn', 'fcn', "
                                         r"'gppn', 'pair-detector', 'ppo', 'vin'\], got 'sac'"),
    (lambda: registry.shipped_model("vin", 28, "hardened"), r"vin variant must be one of \['standard', 'robust', "
                                                           r"'v1', 'robust_v1'\], got 'hardened'"),
    (lambda: registry.shipped_model("vin", 8, "robust"), r"vin variant 'robust' ships for sizes \(28,\), got 8"),
    (lambda: registry.shipped_model("a2c", 8), r"a2c variant must be one of none \(nothing is shipped\)"),
    (lambda: registry.parse_victim("sac:x.zip"), r"victim 'sac:x.zip' is not a known name: expected 'shortest', "
                                                 r"'vin', 'gppn', 'fcn', 'ppo', 'dqn' \(shipped\), or 'vin:PATH', "
                                                 r"'gppn:PATH', 'fcn:PATH', 'ppo:PATH', 'a2c:PATH', 'dqn:PATH' "
                                                 r"\(a model file\)"),
    (lambda: registry.parse_victim("a2c"), r"needs a model file: no A2C model is shipped; pass 'a2c:PATH'"),
    (lambda: registry.parse_victim("", bare_path=True), r"a victim must be a non-empty string"),
])
def test_bad_names_give_one_line_errors_naming_what_is_allowed(call, message):
    with pytest.raises(ValueError, match=message) as info:
        call()
    assert "\n" not in str(info.value)


def test_one_parser_of_victim_names():
    assert registry.parse_victim("vin") == ("vin", "")
    assert registry.parse_victim("dqn:runs/d.zip") == ("dqn", "runs/d.zip")
    assert parse_victim("C:/x.pt") == registry.parse_victim("C:/x.pt", bare_path=True) == ("vin", "C:/x.pt")
    assert parse_victim("a2c:m.zip") == ("a2c", "m.zip")
    assert sorted(VICTIM_KINDS) == sorted(registry.VICTIM_KINDS)
    assert registry.victim_name("ppo") == "ppo" and registry.victim_name("ppo", "m.zip") == "ppo:m.zip"
    with pytest.raises(ValueError, match="not a known name"):
        resolve_victim("sac", 8)


def test_victims_are_loaded_once_per_resolved_file(tmp_path, monkeypatch):
    clear_victims()
    shipped = load_victim("vin", 8)
    assert isinstance(shipped, VINPolicy) and shipped.size == 8
    assert load_victim(f"vin:{shipped_vin_path(8)}", 8) is shipped is resolve_victim("vin", 8)
    monkeypatch.chdir(shipped_vin_path(8).parent)
    assert load_victim("vin:vin_8x8.pt", 8) is shipped
    assert ModelRef.victim("vin", 8).file.resolve() == shipped_vin_path(8).resolve()
    assert load_model(ModelRef("vin", 8, path=shipped_vin_path(8))) is shipped
    assert load_victim("ppo", 8) is load_victim(f"ppo:{shipped_path('ppo', 8)}", 8)
    with pytest.raises(FileNotFoundError):
        load_victim(f"vin:{tmp_path / 'missing.pt'}", 8)
    assert load_victim("vin", 8) is shipped
    assert VICTIM_CACHE_SIZE == 16
    clear_victims()
    assert load_victim("vin", 8) is not shipped


def test_one_door_for_models(tmp_path, recwarn):
    import pickle
    import warnings

    from agents import FCNPolicy, GPPNPolicy
    from agents.learned import LEARNED_POLICIES
    from agents.models import clear_models

    assert (GPPNPolicy, FCNPolicy) == (LEARNED_POLICIES["gppn"], LEARNED_POLICIES["fcn"])
    ref = ModelRef("vin", 8)
    assert ref.shipped and ref.name == "vin" and ref.digest == ref.recorded_digest
    assert ModelRef("vin", 28, "robust").name == f"vin:{registry.model_path('vin', 28, 'robust')}"
    assert ModelRef("ppo", 8, path="").shipped and ModelRef.victim("dqn:d.zip", 8).path == "d.zip"
    clear_models()
    vin = load_model(ref, ref.recorded_digest)
    assert load_model(ModelRef("vin", 8, path=shipped_vin_path(8))) is vin is load_victim("vin", 8)
    with pytest.raises(ValueError, match=r"not the one this run started with .*every worker needs the same file"):
        load_model(ref, "0" * 64)
    detector = load_model(ModelRef("detector", 8))
    assert detector.size == 8 and load_model(ModelRef("detector", 8)) is detector
    with pytest.raises(ValueError, match=r"ships for sizes \(28,\), got 8"):
        ModelRef("pair-detector", 8).check()
    # The digest is read once per state of the file: a rewritten file is read again.
    copy = tmp_path / "v.pt"
    copy.write_bytes(shipped_vin_path(8).read_bytes())
    assert registry.file_digest(copy) == ref.digest
    copy.write_bytes(b"other bytes")
    assert registry.file_digest(copy) != ref.digest
    # A raw pickle (protocol 4) is refused in one line, without torch's warnings.
    raw = tmp_path / "raw.pt"
    raw.write_bytes(pickle.dumps({"a": 1}, protocol=4))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError) as info:
            load_model(ModelRef("vin", 8, path=raw))
    assert "\n" not in str(info.value) and "raw.pt" in str(info.value)
