"""The robustness study (``gridnav robustness``): its common-maps view, every agent attacked on the same solved maps."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from agents.baselines import shipped_path
from agents.threads import torch_threads
from attacks.evaluation import clean_runs
from attacks.strategies import strategy_stream
from gridnav.studies.protocol import MapProtocol
from gridnav.studies.robustness import AGENTS, RobustnessConfig, attack_row, choose_on_paths, load_agent, run_robustness


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_threads(1):
        yield


def test_robustness_common_maps_view_attacks_every_agent_on_the_same_solved_maps(tmp_path):
    config = RobustnessConfig(agents=("vin", "ppo"), n_values=(1,), strategies=("paper",), size=8, maps=24,
                              ppo=str(shipped_path("ppo", 8)), out_dir=str(tmp_path / "rob"), figure=False)
    results = run_robustness(config, log=None)
    maps = MapProtocol(size=8).held_out_maps(24)
    policies = {name: load_agent(name, 8, getattr(config, name)) for name in ("vin", "ppo")}
    cleans = {name: clean_runs(policy, maps) for name, policy in policies.items()}
    solved_all = cleans["vin"].reached & cleans["ppo"].reached
    assert results["common"]["solved_by_all"] == int(solved_all.sum())
    rows = results["rows"]
    assert {(r["agent"], r["attacker"]) for r in rows} == {("vin", "own"), ("ppo", "own"), ("ppo", "vin")}
    # The cells each row used, chosen again as the study chooses them.
    cells = {}
    for path_of in ("vin", "ppo"):
        rng = np.random.default_rng([config.seed, strategy_stream("paper"), 1, AGENTS.index(path_of)])
        cells[path_of] = choose_on_paths(cleans[path_of], "paper", 1, rng, config.params())
    common = solved_all & cells["vin"][1] & cells["ppo"][1]
    assert all(r["common"]["maps"] == int(common.sum()) for r in rows) and common.sum() > 0
    for r in rows:
        chosen, _ = cells[r["agent"] if r["attacker"] == "own" else "vin"]
        row, per_map = attack_row(policies[r["agent"]], cleans[r["agent"]], chosen, common)
        assert row["solved"] == int(common.sum())  # every common map is solved clean by this agent
        assert r["common"]["success"] == per_map["success_steps"].tolist()
        assert r["common"]["summary"]["steps"]["successes"] == int(per_map["success_steps"].sum())
    (test,) = [t for t in results["common"]["paired"] if t["attacker"] == "own"]
    own: dict = {}
    for r in rows:  # the first own-path row of each agent, as the paired test's
        if r["attacker"] == "own":
            own.setdefault(r["agent"], np.array(r["common"]["success"]))
    vin_own, ppo_own = own["vin"], own["ppo"]
    assert (test["a"], test["b"]) == ("vin", "ppo")
    assert (test["a_only"], test["b_only"]) == (int((vin_own & ~ppo_own).sum()), int((ppo_own & ~vin_own).sum()))
    table = (tmp_path / "rob" / "robustness.md").read_text()
    assert table.startswith("| agent | attacker path |") and "solves clean" in table and "McNemar" in table
    with open(tmp_path / "rob" / "robustness.csv") as fh:
        csv_rows = list(csv.DictReader(fh))
    assert all(int(r["common_maps"]) == int(common.sum()) for r in csv_rows)
