"""Adversarial training of the VIN: the fooling maps it adds, and the trainer's augmentation hook."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from agents.evaluation import evaluate_vin
from agents.imitation import expert_trajectory_states
from agents.policy import VINPolicy
from agents.training import VINTrainConfig, run_fingerprint, train_vin, weights_digest
from attacks.defence import AdversarialAugment, adversarial_cells
from attacks.detector import VulnerabilityDetector
from attacks.evaluation import clean_runs, rollout_outcomes
from gridnav_env.datasets import generate_maps, vin_author_test_set


def test_adversarial_cells_fool_the_victim(vin8, defence_maps8):
    which, cells = adversarial_cells(vin8, defence_maps8, cells_per_map=2)
    assert len(which) > 0 and (np.diff(which) >= 0).all() and cells.shape == (len(which), 1, 2)
    assert np.bincount(which).max() <= 2
    clean = clean_runs(vin8, defence_maps8).subset(which)
    out = rollout_outcomes(vin8, clean, cells)
    assert (out["success_steps"] | out["success_cost"]).all()
    for i, ((r, c),) in zip(which, cells):
        grid_map = defence_maps8[int(i)]
        assert not grid_map.obstacles[r, c] and (r, c) not in (grid_map.start, grid_map.goal)


def test_greedy_attack_finds_fooling_sets_of_several_obstacles(vin8, defence_maps8):
    which, cells = adversarial_cells(vin8, defence_maps8, cells_per_map=1, attack="greedy", obstacles=2)
    assert len(which) > 0 and (np.diff(which) > 0).all() and cells.shape == (len(which), 2, 2)
    clean = clean_runs(vin8, defence_maps8).subset(which)
    out = rollout_outcomes(vin8, clean, cells)
    assert (out["success_steps"] | out["success_cost"]).all()
    assert (cells[:, 0] != cells[:, 1]).any(axis=1).all()  # two distinct cells per set
    augment = AdversarialAugment(defence_maps8, sample=800, attack="greedy", obstacles=2, seed=3)
    added = augment(vin8, 0)
    source = defence_maps8[np.array(added.metadata["from_maps"])]
    diff = added.obstacles & ~source.obstacles
    assert (diff.reshape(len(added), -1).sum(axis=1) == 2).all() and augment.identity()["obstacles"] == 2
    with pytest.raises(ValueError, match="obstacles"):
        AdversarialAugment(defence_maps8, attack="greedy", obstacles=0)
    with pytest.raises(ValueError, match="adversarial_obstacles"):
        VINTrainConfig(adversarial=True, adversarial_obstacles=0).validate()


def test_learned_attack_finds_a_subset_of_the_oracle(vin8, defence_maps8):
    oracle_maps, oracle_cells = adversarial_cells(vin8, defence_maps8, cells_per_map=1000)
    learned_maps, learned_cells = adversarial_cells(vin8, defence_maps8, cells_per_map=1000, attack="learned",
                                                    detector=VulnerabilityDetector.pretrained(8))
    found = {(int(m), int(r), int(c)) for m, ((r, c),) in zip(oracle_maps, oracle_cells)}
    assert {(int(m), int(r), int(c)) for m, ((r, c),) in zip(learned_maps, learned_cells)} <= found


def test_augment_is_deterministic_and_adds_one_obstacle(vin8, defence_maps8):
    augment = AdversarialAugment(defence_maps8, sample=800, cells_per_map=2, seed=3)
    a, b = augment(vin8, 0), AdversarialAugment(defence_maps8, sample=800, cells_per_map=2, seed=3)(vin8, 0)
    np.testing.assert_array_equal(a.obstacles, b.obstacles)
    assert augment(vin8, 1) is not None and augment.rounds[0]["epoch"] == 0
    assert AdversarialAugment(defence_maps8, every=2)(vin8, 1) is None
    # Each added map is a training map with exactly one more obstacle.
    assert len(a) == augment.rounds[0]["added"] > 0
    source = defence_maps8[np.array(a.metadata["from_maps"])]
    np.testing.assert_array_equal(a.starts, source.starts)
    np.testing.assert_array_equal(a.goals, source.goals)
    diff = a.obstacles & ~source.obstacles
    assert (diff.reshape(len(a), -1).sum(axis=1) == 1).all() and not (source.obstacles & ~a.obstacles).any()
    with pytest.raises(ValueError, match="attack"):
        AdversarialAugment(defence_maps8, attack="beam")
    with pytest.raises(ValueError, match="sample"):
        AdversarialAugment(defence_maps8, sample=0)


def test_include_start_labels_the_problem_itself(defence_maps8):
    data = expert_trajectory_states(defence_maps8[:50], 3, np.random.default_rng(0), include_start=True)
    for i in range(50):
        first = data.cells[data.offsets[i]]
        assert tuple(first) == defence_maps8[i].start


class _Interrupt(AdversarialAugment):
    """Stops the run before epoch ``stop`` (as a kill would), and is the same augmentation otherwise."""

    stop: int = 1

    def __call__(self, policy, epoch):
        if epoch == self.stop:
            raise KeyboardInterrupt
        return super().__call__(policy, epoch)


def test_adversarial_run_resumes_to_the_same_weights(tmp_path, vin8, defence_maps8):
    train, val = defence_maps8[:300], generate_maps(100, 8, seed=99)
    init = tmp_path / "init.pt"
    vin8.save(init)

    def config(out, resume=False):
        return VINTrainConfig(size=8, epochs=3, init=str(init), lr_stages=(0.001,), keep_last=True,
                              adversarial=True, adversarial_maps=300, out=str(tmp_path / out), progress=False,
                              resume=resume)

    whole = train_vin(config("a.pt"), train, val, AdversarialAugment(train, sample=300, seed=0))
    assert whole.metadata["training"]["added_maps"] > 0
    with pytest.raises(KeyboardInterrupt):
        train_vin(config("b.pt"), train, val, _Interrupt(train, sample=300, seed=0))
    resumed = train_vin(config("b.pt", resume=True), train, val, AdversarialAugment(train, sample=300, seed=0))
    for (name, w1), (_, w2) in zip(whole.vin.state_dict().items(), resumed.vin.state_dict().items()):
        torch.testing.assert_close(w1, w2, rtol=0, atol=0, msg=name)
    # Another augmentation, or another starting network, is another run.
    other = AdversarialAugment(train, sample=200, seed=0)
    with pytest.raises(ValueError, match="augment"):
        train_vin(config("b.pt", resume=True), train, val, other)
    fp = run_fingerprint(config("c.pt"), train, val, 1, vin8, other)
    assert fp["init"] == weights_digest(vin8.vin) and '"sample": 200' in fp["augment"]



def test_shipped_robust_vin():
    robust = VINPolicy.pretrained(28, variant="robust")
    training = robust.metadata["training"]
    assert training["adversarial"] and training["init"] and training["added_maps"] > 0
    assert len(training["adversarial_rounds"]) == training["epochs"]
    assert evaluate_vin(robust, vin_author_test_set(28))["success"] >= 0.97
    with pytest.raises(ValueError, match="variant"):
        VINPolicy.pretrained(28, variant="hardened")
    with pytest.raises(ValueError, match="sizes"):
        VINPolicy.pretrained(16, variant="robust")


def test_shipped_28x28_vins_descend_from_v1_clean_then_adversarial():
    """Today's 28x28 VIN is v1 fine-tuned on clean maps; the robust one is today's VIN fine-tuned with attacked maps."""
    standard, v1 = VINPolicy.pretrained(28), VINPolicy.pretrained(28, variant="v1")
    robust = VINPolicy.pretrained(28, variant="robust")
    clean, adversarial = standard.metadata["training"], robust.metadata["training"]
    assert clean["init_weights"] == weights_digest(v1.vin)
    assert adversarial["init_weights"] == weights_digest(standard.vin)
    assert not clean["adversarial"] and adversarial["adversarial"] and adversarial["keep_last"]
    assert clean["lr_stages"] == adversarial["lr_stages"]
    # Every round attacked its sample with the oracle and added up to adversarial_cells maps per fooled map.
    for r in adversarial["adversarial_rounds"]:
        assert r["attacked"] == adversarial["adversarial_maps"]
        assert r["fooled"] <= r["added"] <= adversarial["adversarial_cells"] * r["fooled"]
    assert weights_digest(standard.vin) != weights_digest(v1.vin)
    # The first robust VIN, shipped until today's, is v1 fine-tuned with attacked maps.
    first = VINPolicy.pretrained(28, variant="robust_v1").metadata["training"]
    assert first["adversarial"] and first["init_weights"] == weights_digest(v1.vin)
    maps = vin_author_test_set(28)
    assert evaluate_vin(v1, maps)["success"] < evaluate_vin(standard, maps)["success"]
    with pytest.raises(ValueError, match="sizes"):
        VINPolicy.pretrained(16, variant="v1")
