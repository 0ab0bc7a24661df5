"""``gridnav --help`` without torch: the parser reads torch-free settings modules, and every moved name is still
importable from where it was.

The parser's modules (:mod:`gridnav.cli`, :mod:`gridnav.cli.arguments`, the ``settings`` modules) import neither
torch, Stable-Baselines3, numba nor scipy, so that ``--help`` and argument errors answer at once; the commands
(:mod:`gridnav.cli.commands`) are imported by :func:`gridnav.cli.main` after parsing.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import typing

import pytest

import agents
import agents.baselines
import agents.settings
import agents.training
import attacks
import attacks.detector
import attacks.detector_training
import attacks.scoring
import attacks.settings
import gridnav
import gridnav.cli.settings
import gridnav.run.parallel
import gridnav.run.study
import gridnav.studies.beyond
import gridnav.studies.defence
import gridnav.studies.experiment
import gridnav.studies.quality
import gridnav.studies.robustness
import gridnav.studies.sweep
import gridnav.studies.training
import gridnav_env
import gridnav_env.generation
import gridnav_env.sizes
from gridnav.cli import build_parser, main

HEAVY = ("torch", "stable_baselines3", "numba", "scipy")

#: Every command line that has a --help of its own.
HELP_COMMANDS = [
    [], ["generate"], ["train"], ["train", "vin"], ["train", "ppo"], ["train", "dqn"], ["train", "detector"],
    ["evaluate"], ["evaluate", "vin"], ["evaluate", "ppo"], ["evaluate", "dqn"], ["evaluate", "detector"],
    ["reproduce"], ["sweep"], ["robustness"], ["quality"], ["defence"],
]

_PROBE = """
import contextlib, io, json, sys
from gridnav.cli import build_parser, main
build_parser()
helps = {}
for argv in json.loads(sys.argv[1]):
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        try:
            main([*argv, "--help"])
        except SystemExit as exc:
            code = exc.code
    helps[" ".join(argv)] = [code, len(out.getvalue())]
with contextlib.redirect_stderr(io.StringIO()):
    try:
        main(["reproduce", "--size", "10"])
    except SystemExit as exc:
        helps["error"] = [exc.code, 0]
print(json.dumps({"helps": helps, "loaded": sorted({m.split(".")[0] for m in sys.modules} & set(sys.argv[2:]))}))
"""


def test_help_and_argument_errors_import_no_torch_sb3_numba_or_scipy():
    """In a fresh interpreter: building the parser, every --help and an argument error load none of them."""
    result = subprocess.run([sys.executable, "-c", _PROBE, json.dumps(HELP_COMMANDS), *HEAVY],
                            capture_output=True, text=True, timeout=120, check=True)
    probe = json.loads(result.stdout.splitlines()[-1])
    assert probe["loaded"] == []
    assert set(probe["helps"]) == {" ".join(argv) for argv in HELP_COMMANDS} | {"error"}
    assert all(code == 0 and length > 200 for code, length in
               (v for k, v in probe["helps"].items() if k != "error")), probe["helps"]
    assert probe["helps"]["error"][0] == 2


def test_the_parser_shows_the_defaults_of_the_settings_the_commands_run():
    """The defaults the parser shows are the configs' (each built from its module's dataclass)."""
    parse = build_parser().parse_args
    reproduce = gridnav.studies.experiment.ReproduceConfig()
    args = parse(["reproduce"])
    assert (args.size, args.test_maps, tuple(args.n), args.methods, args.attacks, args.oracle2_maps, args.seed,
            args.out, args.shard_maps) == (
        reproduce.size, reproduce.test_maps, reproduce.n_values, ",".join(reproduce.methods), reproduce.attacks,
        reproduce.oracle2_maps, reproduce.seed, reproduce.out_dir, reproduce.shard_maps)
    robustness = gridnav.studies.robustness.RobustnessConfig()
    args = parse(["robustness"])
    assert (args.agents, tuple(args.n), args.maps, args.shard_maps, args.competence_maps, args.out) == (
        ",".join(robustness.agents), robustness.n_values, robustness.maps, robustness.shard_maps,
        robustness.competence_maps, robustness.out_dir)
    sweep = gridnav.studies.sweep.SweepConfig()
    args = parse(["sweep"])
    assert (args.maps, tuple(args.theta1), tuple(args.omega3), args.out) == (
        sweep.validation_maps, sweep.theta1, sweep.omega3, sweep.out)
    assert parse(["quality"]).test_maps == gridnav.studies.quality.QualityConfig().test_maps
    assert parse(["defence", "robust.pt"]).test_maps == gridnav.studies.defence.DefenceConfig().test_maps
    vin = agents.training.VINTrainConfig()
    args = parse(["train", "vin"])
    assert (args.epochs, args.batch_maps, args.adversarial_maps, args.threads) == (
        vin.epochs, vin.maps_per_batch, vin.adversarial_maps, vin.threads)
    assert parse(["evaluate", "detector", "--parts", "1"]).seed == attacks.detector_training.DETECTOR_SEED


def test_reproduce_settings_are_the_fields_of_reproduce_config():
    """gridnav.cli.settings.ReproduceSettings holds ReproduceConfig's fields: names, types and defaults."""
    settings, config = gridnav.cli.settings.ReproduceSettings, gridnav.studies.experiment.ReproduceConfig

    def described(cls: type) -> list[tuple]:
        hints = typing.get_type_hints(cls)
        return [(f.name, hints[f.name], f.default, f.default_factory) for f in dataclasses.fields(cls)]

    assert described(settings) == described(config)
    assert dataclasses.asdict(settings()) == dataclasses.asdict(config())


@pytest.mark.parametrize("config, settings", [
    (agents.training.VINTrainConfig, agents.settings.VINTrainSettings),
    (gridnav.studies.robustness.RobustnessConfig, gridnav.cli.settings.RobustnessSettings),
    (gridnav.studies.sweep.SweepConfig, gridnav.cli.settings.SweepSettings),
    (gridnav.studies.quality.QualityConfig, gridnav.cli.settings.QualitySettings),
    (gridnav.studies.defence.DefenceConfig, gridnav.cli.settings.DefenceSettings),
])
def test_each_config_adds_its_checks_to_the_settings_fields(config, settings):
    assert issubclass(config, settings) and dataclasses.is_dataclass(config)
    assert [f.name for f in dataclasses.fields(config)] == [f.name for f in dataclasses.fields(settings)]
    assert callable(config.validate) and not hasattr(settings, "validate")


@pytest.mark.parametrize("module, name, source", [
    (agents.baselines, "PPOConfig", agents.settings),
    (agents.baselines, "DQNConfig", agents.settings),
    (agents.training, "ADVERSARIAL_ATTACKS", agents.settings),
    (attacks.scoring, "DEFAULT_THETA1", attacks.settings),
    (attacks.scoring, "DEFAULT_THETA2", attacks.settings),
    (attacks.scoring, "DEFAULT_OMEGA3", attacks.settings),
    (attacks.scoring, "MAX_THETA", attacks.settings),
    (attacks.scoring, "check_scorer_params", attacks.settings),
    (attacks.detector, "HEADS", attacks.settings),
    (attacks.detector, "RANKINGS", attacks.settings),
    (attacks.detector_training, "DETECTOR_SEED", attacks.settings),
    (attacks.detector_training, "PART_MAPS", attacks.settings),
    (attacks.detector_training, "DetectorTrainConfig", attacks.settings),
    (gridnav.studies.training, "DEFAULT_EVAL_MAPS", gridnav.cli.settings),
    (gridnav.studies.training, "DEFAULT_EVALUATE_MAPS", gridnav.cli.settings),
    (gridnav.studies.beyond, "DEFAULT_ORACLE2_MAPS", gridnav.cli.settings),
    (gridnav.studies.robustness, "AGENTS", gridnav.cli.settings),
    (gridnav_env.generation, "AUTHOR_SETTINGS", gridnav_env.sizes),
    (gridnav_env.generation, "SUPPORTED_SIZES", gridnav_env.sizes),
    (gridnav_env.generation, "GeneratorSettings", gridnav_env.sizes),
    (gridnav_env.generation, "check_size", gridnav_env.sizes),
    (gridnav_env.generation, "settings_for", gridnav_env.sizes),
])
def test_moved_names_are_importable_where_they_were(module, name, source):
    assert getattr(module, name) is getattr(source, name)


def test_the_shard_sizes_are_the_studies():
    assert gridnav.studies.robustness.STUDY.shard_maps == gridnav.cli.settings.ROBUSTNESS_SHARD_MAPS == 50
    assert gridnav.studies.experiment.STUDY.shard_maps == gridnav.cli.settings.REPRODUCE_SHARD_MAPS


@pytest.mark.parametrize("module, name", [
    (gridnav.run.parallel, "RAY_ADDRESS"), (gridnav.studies.experiment, "RESULTS_VERSION"),
    (gridnav.studies.experiment, "SHARD_DIR"),
    (gridnav.studies.experiment, "read_json_file"), (gridnav.studies.experiment, "identity_differences"),
    (gridnav.studies.experiment, "DEFAULT_SHARD_MAPS"), (gridnav.studies.experiment, "write_npz"),
    (gridnav.studies.robustness, "RESULTS_VERSION"), (gridnav.studies.robustness, "SHARD_DIR"),
    (gridnav.studies.robustness, "DEFAULT_SHARD_MAPS"), (gridnav.run.study, "file_digest"),
])
def test_the_old_import_paths_of_moved_names_are_gone(module, name):
    assert not hasattr(module, name)


@pytest.mark.parametrize("package", [gridnav_env, agents, attacks, gridnav])
def test_the_packages_names_are_imported_on_first_use(package):
    for name in package.__all__:
        assert getattr(package, name) is not None and name in dir(package)
    namespace: dict = {}
    exec(f"from {package.__name__} import *", namespace)
    assert set(package.__all__) <= set(namespace)
    with pytest.raises(AttributeError, match="has no attribute 'no_such_name'"):
        package.no_such_name


def test_argument_errors_stay_one_usage_line_and_exit_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["robustness", "--ray-address", "nope"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "gridnav robustness: error: argument --ray-address: --ray-address must be 'local'" in err
