"""Smoke tests of the benchmark scripts: each runs on tiny inputs and reports what its table needs.

The speed targets themselves are checked by running the benchmarks (``python -m benchmarks``), not here.
"""

from __future__ import annotations

import json
import math
import os
import platform

from benchmarks import attack_speed, env_speed, label_speed, planner_speed, vector_speed, vin_speed
from benchmarks.__main__ import combined_markdown, discover, run_benchmark


def _finite_positive(value: float) -> bool:
    return math.isfinite(value) and value > 0


def test_discover_lists_every_speed_module():
    assert discover() == ["attack_speed", "env_speed", "vector_speed", "vin_speed"]


def test_env_speed_smoke(tmp_path):
    out = tmp_path / "env.json"
    results = env_speed.main(["--steps", "300", "--out", str(out)])
    assert json.loads(out.read_text())["ratios"] == results["ratios"]
    assert {row["env_id"] for row in results["steps"]} == {*env_speed.GRIDNAV_IDS, env_speed.MINIGRID_ID}
    assert all(_finite_positive(row["steps_per_s"]) for row in results["steps"])
    assert _finite_positive(results["render"]["render_frames_per_s"])
    assert "MiniGrid" in env_speed.markdown_table(results)


def test_vector_speed_smoke(tmp_path):
    out = tmp_path / "vector.json"
    results = vector_speed.main(["--counts", "1,8", "--native-env-steps", "400", "--sync-env-steps", "80",
                                 "--repeats", "1", "--out", str(out)])
    assert out.is_file() and len(results["rows"]) == 2
    assert "| " in vector_speed.markdown_table(results)


def test_vin_speed_smoke_through_the_runner(tmp_path):
    out = tmp_path / "vin.json"
    entry, table = run_benchmark("vin_speed", ["--size", "8", "--maps", "32", "--per-step-maps", "2",
                                               "--threads", "1", "--out", str(out)])
    assert "error" not in entry, entry.get("error")
    results = entry["results"]
    assert results["size"] == 8 and results["k"] == 10
    sweep = results["thread_sweep"]
    assert [row["threads"] for row in sweep["rows"]] == list(range(1, (os.cpu_count() or 1) + 1))
    assert all(_finite_positive(row["torch_maps_per_s"]) for row in sweep["rows"])
    assert "avx2" in results["cpu"]["simd"] or platform.machine() != "x86_64" or not results["cpu"]["simd"]
    for key in ("plan_maps_per_s", "per_step_maps_per_s", "train_states_per_s", "per_state_train_states_per_s"):
        assert _finite_positive(results[key])
    report = {"machine": {"platform": "test"}, "benchmarks": {"vin_speed": entry}}
    markdown = combined_markdown(report, {"vin_speed": vin_speed.format_table(results)} if table is None else
                                 {"vin_speed": table})
    assert "| vin_speed | plan_maps_per_s |" in markdown


def test_a_failing_benchmark_is_reported_not_raised():
    entry, table = run_benchmark("vin_speed", ["--size", "10"])
    assert table is None and "SystemExit" in entry["error"]


def test_attack_speed_smoke(tmp_path):
    results = attack_speed.main(["--size", "8", "--num-envs", "4", "--steps", "20", "--out", str(tmp_path / "a.json")])
    assert set(results["rows"]) == {"wrapper", "vector"}
    assert all(_finite_positive(row["env_steps_per_s"]) and row["episodes"] > 0 for row in results["rows"].values())
    assert "vector attack / single-env wrapper" in attack_speed.markdown_table(results)


def test_label_speed_smoke(tmp_path):
    out = tmp_path / "labels.json"
    results = label_speed.main(["--size", "8", "--maps", "6", "--out", str(out)])
    assert json.loads(out.read_text())["labels_sha256"] == results["labels_sha256"]
    assert _finite_positive(results["seconds_per_1000_maps"]) and len(results["labels_sha256"]) == 64
    assert label_speed.run(8, 6)["labels_sha256"] == results["labels_sha256"]  # the digest says what was labelled
    assert results["labels_sha256"][:16] in label_speed.markdown_table(results)


def test_planner_speed_smoke(tmp_path):
    out = tmp_path / "planners.json"
    results = planner_speed.main(["--size", "8", "--maps", "16", "--threads", "1", "--repeats", "1",
                                  "--out", str(out)])
    assert json.loads(out.read_text())["best_maps_per_s"] == results["best_maps_per_s"]
    assert set(results["best_maps_per_s"]) == {"vin-numba", "vin-torch", "gppn", "fcn"}
    assert all(_finite_positive(v) for v in results["best_maps_per_s"].values())
    assert results["ratio_to_vin_numba"]["vin-numba"] == 1.0
    assert "| gppn" in planner_speed.markdown_table(results)
