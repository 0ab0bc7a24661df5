"""The VIN: architecture, fold, planning, checkpoints, training."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
import torch

import agents.training as training
import gridnav_env  # noqa: F401  (registers the envs)
from agents import VIN, VINPolicy
from agents.imitation import expert_trajectory_states
from agents.training import VINTrainConfig, best_epoch_index, train_vin
from agents.vin import vin_input
from gridnav_env.datasets import generate_maps
from gridnav_env.planning import expert_actions_batch


@pytest.fixture(scope="module")
def maps8():
    return generate_maps(64, 8, seed=3)


@pytest.fixture(scope="module")
def random_policy8():
    torch.manual_seed(0)
    return VINPolicy(VIN(10), 8)


def test_shapes():
    vin = VIN(5)
    x = vin_input(torch.zeros(3, 16, 16, dtype=torch.bool), torch.tensor([[2, 3], [4, 5], [6, 7]]))
    assert x.shape == (3, 2, 16, 16)
    assert x[0, 1, 2, 3] == 10 and x[0, 1].sum() == 10
    assert vin.q_map(x).shape == (3, 10, 16, 16)
    assert vin.logits_map(x).shape == (3, 8, 16, 16)
    out = vin(x, torch.tensor([0, 0, 2]), torch.tensor([1, 2, 3]), torch.tensor([4, 5, 6]))
    assert out.shape == (3, 8)


def test_parameter_count_matches_the_paper_architecture():
    vin = VIN(36)
    # h: 2*150*9 + 150, r: 150, q: 10*9, w: 10*9, fc: 10*8
    assert sum(p.numel() for p in vin.parameters()) == 2 * 150 * 9 + 150 + 150 + 90 + 90 + 80


def _seeded_vin_and_input(seed: int, k: int, n_maps: int, size: int) -> tuple[VIN, torch.Tensor]:
    """A VIN of ``k`` iterations initialised after ``torch.manual_seed(seed)``, and the input of ``n_maps`` maps."""
    torch.manual_seed(seed)
    vin = VIN(k)
    maps = generate_maps(n_maps, size, seed=0)
    return vin, vin_input(torch.from_numpy(maps.obstacles), torch.from_numpy(maps.goals))


def test_fold_gives_the_same_q():
    vin, x = _seeded_vin_and_input(1, 20, 4, 16)
    with torch.no_grad():
        assert torch.allclose(vin.reward(x), vin.reward(x, fold=True), atol=1e-5)
        q, qf = vin.q_map(x), vin.q_map(x, fold=True)
    assert torch.allclose(q, qf, rtol=1e-4, atol=1e-4)


def test_forward_gathers_from_one_vi_pass():
    vin, x = _seeded_vin_and_input(2, 10, 2, 8)
    with torch.no_grad():
        logits_map = vin.logits_map(x)
        out = vin(x, torch.tensor([1, 0]), torch.tensor([3, 4]), torch.tensor([2, 5]))
    assert torch.allclose(out[0], logits_map[1, :, 3, 2], atol=1e-5)
    assert torch.allclose(out[1], logits_map[0, :, 4, 5], atol=1e-5)


def test_plan_agrees_with_stepping_the_env_with_predict(maps8, random_policy8):
    rollouts = random_policy8.plan(maps8[:20])
    env = gym.make("GridNav-8x8-v1")
    for grid_map, rollout in zip(maps8[:20], rollouts):
        obs, _ = env.reset(options={"map": grid_map})
        cells = [env.unwrapped.agent]
        done = False
        while not done:
            action, state = random_policy8.predict(obs, deterministic=True)
            assert state is None and np.asarray(action).shape == ()
            obs, _, terminated, truncated, _ = env.step(int(action))
            cells.append(env.unwrapped.agent)
            done = terminated or truncated
        assert [tuple(c) for c in rollout.cells.tolist()] == cells
        assert rollout.reached == (cells[-1] == grid_map.goal)


def test_predict_batch(maps8, random_policy8):
    env = gym.make_vec("GridNav-8x8-v1", num_envs=3, vectorization_mode="sync")
    obs, _ = env.reset(seed=0)
    actions, _ = random_policy8.predict(obs)
    assert actions.shape == (3,) and actions.dtype == np.int64
    single = [int(random_policy8.predict(o)[0]) for o in obs]
    assert actions.tolist() == single
    sampled, _ = random_policy8.predict(obs, deterministic=False)
    assert sampled.shape == (3,)


def test_predict_refuses_other_sizes(random_policy8):
    with pytest.raises(ValueError, match="trained for 8x8"):
        random_policy8.predict(np.zeros((3, 16, 16), dtype=np.uint8))


def test_save_load_round_trip(tmp_path, maps8, random_policy8):
    path = tmp_path / "vin.pt"
    random_policy8.metadata = {"note": "test"}
    random_policy8.save(path)
    loaded = VINPolicy.load(path, size=8)
    assert loaded.metadata["note"] == "test" and loaded.metadata["k"] == 10
    a = random_policy8.action_maps(maps8.obstacles, maps8.goals)
    b = loaded.action_maps(maps8.obstacles, maps8.goals)
    np.testing.assert_array_equal(a, b)
    assert not list(tmp_path.glob(".*tmp*"))


def test_load_refuses_wrong_size_damage_and_kind(tmp_path, random_policy8):
    path = tmp_path / "vin.pt"
    random_policy8.save(path)
    with pytest.raises(ValueError, match="8x8 maps, not size=28"):
        VINPolicy.load(path, size=28)
    damaged = tmp_path / "damaged.pt"
    damaged.write_bytes(path.read_bytes()[:200])
    with pytest.raises(ValueError, match="not a readable VINPolicy checkpoint"):
        VINPolicy.load(damaged)
    other = tmp_path / "other.pt"
    torch.save({"metadata": json.dumps({"kind": "something"}), "state_dict": {}}, other)
    with pytest.raises(ValueError, match="not 'gridnav.VINPolicy'"):
        VINPolicy.load(other)
    with pytest.raises(FileNotFoundError):
        VINPolicy.load(tmp_path / "missing.pt")


def test_cuda_request_without_cuda_is_refused():
    if torch.cuda.is_available():
        pytest.skip("CUDA is present")
    with pytest.raises(ValueError, match="CUDA is not available"):
        VINPolicy(VIN(10), 8, device="cuda")


def test_imitation_labels_follow_expert_trajectories(maps8):
    data = expert_trajectory_states(maps8, 7, np.random.default_rng(0))
    labels = expert_actions_batch(maps8.obstacles, maps8.goals)
    np.testing.assert_array_equal(data.actions, labels[data.map_index, data.cells[:, 0], data.cells[:, 1]])
    assert (data.actions >= 0).all()
    assert np.all(np.diff(data.map_index) >= 0)
    assert data.offsets[-1] == len(data)


@pytest.mark.parametrize("size", [8, 16, 28])
def test_shipped_checkpoints_load(size):
    policy = VINPolicy.pretrained(size)
    assert policy.size == size and policy.vin.k == {8: 10, 16: 20, 28: 36}[size]
    assert "validation" in policy.metadata


def test_tiny_training_run_and_resume(tmp_path, monkeypatch, interrupt_on):
    common = dict(size=8, maps_per_batch=8, epochs=2, progress=False)
    maps, val_maps = generate_maps(40, 8, seed=0), generate_maps(20, 8, seed=1)
    full = train_vin(VINTrainConfig(out=str(tmp_path / "full.pt"), **common), maps, val_maps)
    assert (tmp_path / "full.pt").is_file()
    assert [r["epoch"] for r in full.metadata["history"]] == [1, 2]
    history = full.metadata["history"]
    assert full.metadata["training"]["best_epoch"] == history[best_epoch_index(history)]["epoch"]

    # Interrupt a second run during epoch 2 (its state after epoch 1 is on disk), then resume it.
    real_evaluate = interrupt_on(training, "evaluate_vin", 2)
    with pytest.raises(KeyboardInterrupt):
        train_vin(VINTrainConfig(out=str(tmp_path / "resumed.pt"), **common), maps, val_maps)
    assert not (tmp_path / "resumed.pt").exists()
    monkeypatch.setattr(training, "evaluate_vin", real_evaluate)
    resumed = train_vin(VINTrainConfig(out=str(tmp_path / "resumed.pt"), resume=True, **common), maps, val_maps)
    for a, b in zip(full.vin.state_dict().values(), resumed.vin.state_dict().values()):
        assert torch.equal(a, b)
    assert [r["epoch"] for r in resumed.metadata["history"]] == [1, 2]
    assert resumed.metadata["training"]["maps"]["count"] == 40


def test_best_epoch_is_the_highest_success_then_accuracy_then_the_earliest():
    records = [(0.9, 0.99), (1.0, 0.95), (1.0, 0.99), (1.0, 0.99), (0.99, 1.0)]
    history = [{"val_success": s, "val_accuracy": a} for s, a in records]
    assert best_epoch_index(history) == 2
    with pytest.raises(ValueError, match="empty"):
        best_epoch_index([])


def test_shipped_8x8_vin_is_a_converged_epoch_of_its_run():
    """Its run solves every validation map from epoch 8 on; the epoch kept is the first with the best accuracy."""
    policy = VINPolicy.pretrained(8)
    history, training_meta = policy.metadata["history"], policy.metadata["training"]
    kept = training_meta["best_epoch"]
    assert kept == history[best_epoch_index(history)]["epoch"]
    best_success = max(r["val_success"] for r in history)
    first_at_best = next(r["epoch"] for r in history if r["val_success"] == best_success)
    assert first_at_best < kept and policy.metadata["validation"]["success"] == best_success


def test_training_refuses_maps_of_another_size(tmp_path):
    with pytest.raises(ValueError, match="maps are 16x16 maps but config.size is 8"):
        train_vin(VINTrainConfig(size=8, out=str(tmp_path / "v.pt")), generate_maps(4, 16), generate_maps(4, 8))
    with pytest.raises(TypeError, match="val_maps must be a non-empty MapDataset"):
        train_vin(VINTrainConfig(size=8, out=str(tmp_path / "v.pt")), generate_maps(4, 8), [])


def test_training_config_is_validated():
    with pytest.raises(ValueError, match="size must be one of"):
        VINTrainConfig(size=10).validate()
    with pytest.raises(ValueError, match="epochs must be a positive int"):
        VINTrainConfig(epochs=0).validate()


def test_training_makes_the_directory_of_its_outputs(tmp_path):
    out = tmp_path / "new" / "dir" / "vin.pt"
    train_vin(VINTrainConfig(size=8, epochs=1, maps_per_batch=8, progress=False, out=str(out)),
              generate_maps(8, 8, seed=0), generate_maps(4, 8, seed=1))
    assert out.is_file() and out.with_suffix(".log.jsonl").is_file()
