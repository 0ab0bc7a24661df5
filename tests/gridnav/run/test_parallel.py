"""Scale-out (gridnav.run.parallel): worker processes and Ray give the bytes of one process, resume per shard, errors.

One Ray instance with two CPUs serves the whole module (started once: it takes seconds); the runs with
``ray_address="local"`` find it running and use it.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
import ray

import benchmarks.__main__ as benchmarks_main
import gridnav.run.parallel as parallel
import gridnav.run.study as study
import gridnav.studies.experiment as experiment
import gridnav.studies.robustness as robustness
from benchmarks import parallel_speed
from gridnav.cli import build_parser, main
from gridnav.run.parallel import RayExecutor, ShardStore, make_executor, read_npz, shard_bounds, write_npz
from gridnav.studies.experiment import ReproduceConfig, reproduce, run_identity
from gridnav.studies.robustness import RobustnessConfig, run_robustness

#: A tiny 8x8 run with every kind of unit: Table 1 rows and query-matched baselines (one random stream each,
#: one task), sharded rows, the learned rows' shared detector pass and the two-obstacle oracle; 3 shards of 16.
TINY = dict(size=8, map_set_size=1_100, train_maps=1_000, test_maps=48, n_values=(1, 2), attacks="all,oracle2",
            oracle2_maps=6, figures=False, progress=False, shard_maps=16)

#: The files a reproduce run writes that must be the same bytes however it ran.
SAME_BYTES = ("outcomes.npz", "table1.csv")

TINY_ROBUSTNESS = dict(agents=("vin", "dqn"), n_values=(1,), size=8, maps=24, oracle_maps=3, figure=False,
                       shard_maps=8)


def _silent(*_):
    pass


def _timings_aside(obj):
    """``obj`` without its ``seconds`` (the one thing a run may change) and the output directory."""
    if isinstance(obj, dict):
        return {k: _timings_aside(v) for k, v in obj.items() if k not in ("seconds", "out_dir")}
    if isinstance(obj, list):
        return [_timings_aside(v) for v in obj]
    return obj


def _assert_same_run(a: Path, b: Path) -> None:
    for name in SAME_BYTES:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    ra, rb = json.loads((a / "results.json").read_text()), json.loads((b / "results.json").read_text())
    assert _timings_aside(ra) == _timings_aside(rb)
    # the timings are the only difference in the bytes: with them set alike the files are identical
    assert json.dumps(_timings_aside(ra), indent=2) == json.dumps(_timings_aside(rb), indent=2)
    assert not (b / study.SHARD_DIR).exists(), "a finished run leaves no shards behind"


@pytest.fixture(scope="module")
def single(tmp_path_factory):
    """The tiny run in one process."""
    out = tmp_path_factory.mktemp("single")
    return out, reproduce(ReproduceConfig(out_dir=str(out), **TINY), log=_silent)


@pytest.fixture(scope="module")
def ray_local():
    """A local Ray instance with two CPUs for the module, started as ``--ray-address local --workers 2`` starts it."""
    executor = RayExecutor("local", num_cpus=2)
    assert ray.is_initialized() and executor.workers == 2
    yield executor
    executor.close()
    assert not ray.is_initialized()


def test_the_tiny_run_has_every_kind_of_unit(single):
    _, results = single
    plans = experiment.unit_plans(ReproduceConfig(**TINY))
    assert {len(p.shards()) for p in plans} >= {1, 2, 3}  # whole-stream units, the oracle2 sample, sharded units
    assert any(p.name == "learned" and len(p.keys) > 1 for p in plans)
    u = results["units"]["oracle2/n=2"]
    assert u["maps"] == 6 and u["beam"]["maps"] == 6 and u["queries_per_map"] > u["beam"]["queries_per_map"]
    assert u["steps"]["successes"] >= u["beam"]["steps"]["successes"]  # the oracle tries every pair beam tries
    assert u["cost"]["successes"] >= u["beam"]["cost"]["successes"]


def test_worker_processes_write_the_bytes_of_one_process(single, tmp_path):
    out, _ = single
    reproduce(ReproduceConfig(out_dir=str(tmp_path), workers=2, **TINY), log=_silent)
    _assert_same_run(out, tmp_path)


@pytest.mark.slow
def test_ray_writes_the_bytes_of_one_process(single, ray_local, tmp_path):
    out, _ = single
    lines = []
    reproduce(ReproduceConfig(out_dir=str(tmp_path), ray_address="local", **TINY), log=lines.append)
    _assert_same_run(out, tmp_path)
    assert any("on Ray (local, 2 CPUs)" in line for line in lines)


@pytest.mark.slow
def test_an_interrupted_run_resumes_per_shard_with_another_executor(single, ray_local, tmp_path, monkeypatch):
    """Stopped after some shards in one process; resumed on Ray: the finished shards are kept, not rerun."""
    out, _ = single
    plans = experiment.unit_plans(ReproduceConfig(**TINY))
    first_split = next(i for i, p in enumerate(plans) if len(p.shards()) > 1)
    stop = sum(len(p.shards()) for p in plans[:first_split]) + 2  # two shards into the first split unit
    real, calls = experiment.run_shard, []

    def interrupted(*args):
        if len(calls) == stop:
            raise KeyboardInterrupt
        calls.append(args[2].name)
        return real(*args)

    monkeypatch.setattr(experiment, "run_shard", interrupted)
    with pytest.raises(KeyboardInterrupt):
        reproduce(ReproduceConfig(out_dir=str(tmp_path), **TINY), log=_silent)
    monkeypatch.undo()
    kept = sorted((tmp_path / study.SHARD_DIR).rglob("*.npz"))
    assert len(kept) == 2 and {f.parent.name for f in kept} == {plans[first_split].name}, calls
    progress = json.loads((tmp_path / "progress.json").read_text())
    assert 1 <= len(progress["units"]) < len(experiment.unit_keys(ReproduceConfig(**TINY)))
    lines = []
    reproduce(ReproduceConfig(out_dir=str(tmp_path), ray_address="local", **TINY), resume=True, log=lines.append)
    assert f"--resume: {len(kept)} finished shards kept" in " ".join(lines)
    _assert_same_run(out, tmp_path)


def test_the_resume_identity_ignores_where_the_work_runs_but_not_the_shards():
    base = run_identity(ReproduceConfig(**TINY))
    assert run_identity(ReproduceConfig(**{**TINY, "workers": 2, "ray_address": "auto"})) == base
    assert run_identity(ReproduceConfig(**{**TINY, "shard_maps": 7}))["shard_maps"] == 7
    # the settings of a run without the new attacks are recorded as before
    table1 = ReproduceConfig(size=8).results_config()
    assert "attacks" not in table1 and "oracle2_maps" not in table1 and "workers" not in table1


def test_resume_refuses_another_sharding(single, tmp_path):
    out, _ = single
    reproduce(ReproduceConfig(out_dir=str(tmp_path), **{**TINY, "attacks": "table1"}), log=_silent)
    with pytest.raises(ValueError, match="shard_maps"):
        reproduce(ReproduceConfig(out_dir=str(tmp_path), **{**TINY, "attacks": "table1", "shard_maps": 5}),
                  resume=True, log=_silent)


def _robustness_files(out: Path) -> tuple:
    """What a study wrote, its timings aside (the CSV's seconds column, the JSON's seconds)."""
    csv_rows = [line.split(",") for line in (out / "robustness.csv").read_text().splitlines()]
    at = csv_rows[0].index("seconds")
    return (_timings_aside(json.loads((out / "robustness.json").read_text())),
            [r[:at] + r[at + 1:] for r in csv_rows], (out / "robustness.md").read_bytes())


@pytest.mark.slow
def test_robustness_on_ray_and_resumed_gives_the_numbers_of_one_process(ray_local, tmp_path, monkeypatch):
    run_robustness(RobustnessConfig(out_dir=str(tmp_path / "one"), **TINY_ROBUSTNESS), log=None)
    run_robustness(RobustnessConfig(out_dir=str(tmp_path / "ray"), ray_address="local", **TINY_ROBUSTNESS), log=None)
    one = _robustness_files(tmp_path / "one")
    assert _robustness_files(tmp_path / "ray") == one
    assert one[0]["oracle"]["maps"] == 3 and len(one[0]["rows"]) == 2 * 2 + 2  # VIN; DQN own and transfer

    real, calls = robustness.robustness_shard, []

    def stop_after_four(*args):
        if len(calls) == 4:
            raise KeyboardInterrupt
        calls.append(args[2])
        return real(*args)

    monkeypatch.setattr(robustness, "robustness_shard", stop_after_four)
    resumed_dir = tmp_path / "resumed"
    with pytest.raises(KeyboardInterrupt):
        run_robustness(RobustnessConfig(out_dir=str(resumed_dir), **TINY_ROBUSTNESS), log=None)
    assert len(list((resumed_dir / study.SHARD_DIR).rglob("*.npz"))) == 4
    monkeypatch.undo()
    run_robustness(RobustnessConfig(out_dir=str(resumed_dir), workers=1, **TINY_ROBUSTNESS), log=None, resume=True)
    assert _robustness_files(resumed_dir) == one
    assert not (resumed_dir / study.SHARD_DIR).exists()
    with pytest.raises(ValueError, match="other settings"):
        run_robustness(RobustnessConfig(out_dir=str(resumed_dir), **{**TINY_ROBUSTNESS, "maps": 20}), log=None,
                       resume=True)


SCALE_OUT_ERRORS = [
    (["--workers", "0"], "--workers: expected a positive integer (worker processes; 1: all work in this process), "
                         "got 0"),
    (["--workers", "-1"], "got -1"),
    (["--workers", "two"], "--workers: expected a positive integer (worker processes; 1: all work in this "
                           "process), got 'two'"),
    (["--ray-address", "nohost"], "--ray-address must be 'local' (start Ray here), 'auto' or [ray://]HOST:PORT"),
    (["--ray-address", "host:99999"], "got 'host:99999'"),
    (["--shard-maps", "0"], "--shard-maps: expected a positive integer, got 0"),
]
ATTACK_ERRORS = [
    (["--attacks", "all,oracle3"], "expected comma-separated attack sets among table1, all, oracle2"),
    (["--oracle2-maps", "0"], "expected a positive integer or 'all', got 0"),
]


@pytest.mark.parametrize("command, argv, message", [("reproduce", *e) for e in SCALE_OUT_ERRORS + ATTACK_ERRORS]
                         + [("robustness", *e) for e in SCALE_OUT_ERRORS])
def test_bad_scale_out_options_are_one_line_errors(command, argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        main([command, *argv])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_bad_settings_in_the_library_name_the_setting():
    for kwargs, message in (({"workers": 0}, "workers must be a positive int"),
                            ({"workers": True}, "workers must be a positive int"),
                            ({"shard_maps": 0}, r"shard_maps must be an int in \[1, 1000000\]"),
                            ({"ray_address": "x"}, "ray_address must be 'local'"),
                            ({"attacks": "oracle2"}, "attacks must be one of"),
                            ({"oracle2_maps": 0}, "oracle2_maps must be a positive int or None")):
        with pytest.raises(ValueError, match=message):
            ReproduceConfig(**kwargs).validate()
    with pytest.raises(ValueError, match="workers must be a positive int"):
        RobustnessConfig(workers=-1).validate()


def test_ray_missing_says_how_to_install_it(monkeypatch):
    monkeypatch.setattr(parallel, "ray", None)
    with pytest.raises(ValueError, match=r'--ray-address local needs Ray.*pip install "gridnav\[ray\]"'):
        make_executor(2, "local")
    assert isinstance(make_executor(1), parallel.InProcessExecutor)  # the rest works without Ray


def test_attack_sets_parse_in_any_order():
    from_cli = {text: build_parser().parse_args(["reproduce", "--attacks", text]).attacks
                for text in ("all", "oracle2", "oracle2,all", "table1,oracle2", "table1")}
    assert from_cli == {"all": "all", "oracle2": "table1,oracle2", "oracle2,all": "all,oracle2",
                        "table1,oracle2": "table1,oracle2", "table1": "table1"}
    args = build_parser().parse_args(["reproduce", "--oracle2-maps", "all", "--workers", "3"])
    assert args.oracle2_maps is None and args.workers == 3


def test_npz_files_are_the_same_bytes_every_time(tmp_path):
    arrays = {"a:x": np.arange(5), "b:y": np.ones((2, 3), dtype=bool), "c:z": np.float64(1.5)}
    write_npz(tmp_path / "one.npz", arrays)
    time.sleep(2.1)  # zip timestamps have a 2 s grain
    write_npz(tmp_path / "two.npz", arrays)
    assert (tmp_path / "one.npz").read_bytes() == (tmp_path / "two.npz").read_bytes()
    back = read_npz(tmp_path / "one.npz", "test")
    assert list(back) == list(arrays) and all(np.array_equal(back[k], arrays[k]) for k in arrays)
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="is damaged"):
        read_npz(tmp_path / "bad.npz", "--resume: shard")


def test_shards_and_the_store(tmp_path):
    assert shard_bounds(10, 4) == [(0, 4), (4, 8), (8, 10)] and shard_bounds(0, 4) == []
    store = ShardStore(tmp_path / "shards")
    assert store.load("unit_n=1", 0, 4) is None
    store.save("unit_n=1", 0, 4, {"x": np.arange(4)})
    assert np.array_equal(store.load("unit_n=1", 0, 4)["x"], np.arange(4))
    with pytest.raises(ValueError, match="letters, digits"):
        store.path("../escape", 0, 1)
    store.remove_stage("unit_n=1")
    assert not (tmp_path / "shards").exists()


def test_the_parallel_benchmark_is_opt_in_and_reports_what_it_compared(capsys):
    from_runner = benchmarks_main.discover()
    assert "parallel_speed" not in from_runner and "parallel_speed" in benchmarks_main.OPT_IN
    with pytest.raises(SystemExit):
        parallel_speed.main(["--workers", "1"])
    assert "--workers must be at least 2" in capsys.readouterr().err
    table = parallel_speed.markdown_table({
        "attacks": "all", "size": 28, "test_maps": 500, "machine": {"cpus": 2}, "speed_up": 1.5,
        "rows": [{"workers": 1, "seconds": 3.0, "load_average_before": 1.0, "load_average_after": 1.2},
                 {"workers": 2, "seconds": 2.0, "load_average_before": 1.2, "load_average_after": 1.3}],
        "identical": {"outcomes.npz": True, "results.json (timings aside)": False}})
    assert "| 2 | 2.0 | 1.20 | 1.30 |" in table and "speed-up: 1.50x" in table and "DIFFERENT" in table
