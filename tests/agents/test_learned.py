"""The learned planners beside the VIN: the GPPN and the reactive FCN (agents.learned, agents.gppn, agents.fcn).

Planning against stepping the env, checkpoints and their refusals, predict, training and resume, the CLI and
the victim loader, all on 8x8 maps with tiny networks.
"""

from __future__ import annotations

import json
import time

import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import run_cli

import agents.training as training
import gridnav_env
from agents import registry
from agents.evaluation import evaluate_vin
from agents.fcn import FCN
from agents.gppn import GPPN
from agents.learned import LEARNED_POLICIES, MAX_ABS_WEIGHT, FCNPolicy, GPPNPolicy, LearnedPolicy, check_weights
from agents.policy import VINPolicy
from agents.settings import PLANNER_LR_STAGES
from agents.training import VINTrainConfig, train_vin
from agents.victims import load_victim_file
from agents.vin import VIN, vin_input
from gridnav_env.datasets import vin_author_test_set
from gridnav_env.planners import PredictPlanner

#: Tiny networks of each learned planner: seconds to train, milliseconds to plan.
TINY = {"gppn": (GPPNPolicy, lambda: GPPN(k=4, l_h=4, f=3)), "fcn": (FCNPolicy, lambda: FCN(width=4))}
#: The same shapes as training settings.
TINY_TRAIN = {"gppn": dict(width=4, k=4, kernel=3), "fcn": dict(width=4)}


def tiny_policy(kind: str, seed: int = 0) -> LearnedPolicy:
    cls, make = TINY[kind]
    torch.manual_seed(seed)
    return cls(make(), 8)


@pytest.fixture(scope="module")
def maps8():
    return gridnav_env.generate_maps(20, 8, seed=5)


@pytest.fixture(scope="module")
def train_maps():
    return gridnav_env.generate_maps(32, 8, seed=0), gridnav_env.generate_maps(16, 8, seed=1)


@pytest.fixture(scope="module")
def trained_gppn(tmp_path_factory, train_maps):
    """A tiny GPPN trained for 3 epochs: it reaches the goal on some maps (an untrained one on almost none)."""
    maps, val_maps = train_maps
    out = tmp_path_factory.mktemp("trained") / "gppn.pt"
    return train_vin(VINTrainConfig(size=8, network="gppn", **TINY_TRAIN["gppn"], epochs=3, maps_per_batch=8,
                                    lr_stages=PLANNER_LR_STAGES, out=str(out), progress=False), maps, val_maps)


def _policy(kind: str, request) -> LearnedPolicy:
    return request.getfixturevalue("trained_gppn") if kind == "trained-gppn" else tiny_policy(kind)


#: ``main(argv)``'s exit status and its stderr, which must hold no traceback.
_cli = run_cli


def _one_line_naming(exc: pytest.ExceptionInfo, path) -> str:
    message = str(exc.value)
    assert "\n" not in message and str(path) in message, message
    return message


# -- 1. planning is the rollout of its own predict ---------------------------------------------------
@pytest.mark.parametrize("kind", ["gppn", "fcn", "trained-gppn"])
def test_plan_arrays_equals_stepping_the_env_with_predict(kind, maps8, request):
    policy = _policy(kind, request)
    trajectory, steps, reached = policy.plan_arrays(maps8)
    if kind == "trained-gppn":
        assert 0 < reached.sum() < len(maps8)  # both endings: the goal and the step budget
    assert trajectory.shape[0] == steps.shape[0] == reached.shape[0] == len(maps8)
    env = gym.make("GridNav-8x8-v1")
    for i, grid_map in enumerate(maps8):
        obs, _ = env.reset(options={"map": grid_map})
        cells = [tuple(env.unwrapped.agent)]
        done = False
        while not done:
            action, state = policy.predict(obs, deterministic=True)
            assert state is None and np.asarray(action).shape == ()
            obs, _, terminated, truncated, _ = env.step(int(action))
            cells.append(tuple(env.unwrapped.agent))
            done = terminated or truncated
        assert int(steps[i]) == len(cells) - 1, i
        assert [tuple(c) for c in trajectory[i, : steps[i] + 1].tolist()] == cells, i
        assert bool(reached[i]) == (cells[-1] == tuple(grid_map.goal)), i
        # Entries after the end repeat the last cell.
        assert (trajectory[i, steps[i]:] == trajectory[i, steps[i]]).all(), i


@pytest.mark.parametrize("kind", ["gppn", "fcn", "trained-gppn"])
def test_predict_planner_over_the_policy_equals_its_plan_arrays(kind, maps8, request):
    policy = _policy(kind, request)
    planned = policy.plan_arrays(maps8)
    stepped = PredictPlanner(policy, size=8).plan_arrays(maps8)
    for a, b in zip(planned, stepped):
        np.testing.assert_array_equal(a, b)
    rollouts = policy.plan(maps8)
    assert [r.reached for r in rollouts] == planned[2].tolist()


@pytest.mark.parametrize("kind", ["gppn", "fcn"])
def test_action_maps_are_the_argmax_of_the_network_and_forward_gathers_them(kind, maps8):
    policy = tiny_policy(kind)
    x = vin_input(torch.from_numpy(maps8.obstacles), torch.from_numpy(maps8.goals))
    with torch.no_grad():
        logits = policy.net.logits_map(x)
        out = policy.net(x, torch.tensor([3, 0]), torch.tensor([1, 6]), torch.tensor([2, 7]))
    assert logits.shape == (len(maps8), 8, 8, 8)
    assert torch.equal(out[0], logits[3, :, 1, 2]) and torch.equal(out[1], logits[0, :, 6, 7])
    np.testing.assert_array_equal(policy.action_maps(maps8.obstacles, maps8.goals), logits.argmax(1).numpy())
    with pytest.raises(ValueError, match="trained for 8x8"):
        policy.action_maps(np.zeros((1, 16, 16), dtype=bool), np.zeros((1, 2), dtype=np.int64))


# -- 2. checkpoints ----------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["gppn", "fcn"])
def test_save_load_round_trip(kind, tmp_path, maps8):
    policy = tiny_policy(kind)
    policy.metadata = {"note": "test"}
    path = tmp_path / f"{kind}.pt"
    policy.save(path)
    loaded = type(policy).load(path, size=8)
    assert type(loaded) is type(policy)
    assert loaded.metadata["note"] == "test" and loaded.metadata["kind"] == type(policy).checkpoint_kind()
    assert loaded.net.hyperparameters() == policy.net.hyperparameters()
    for key, value in policy.net.hyperparameters().items():
        assert loaded.metadata[key] == value
    np.testing.assert_array_equal(policy.action_maps(maps8.obstacles, maps8.goals),
                                  loaded.action_maps(maps8.obstacles, maps8.goals))
    for a, b in zip(policy.net.state_dict().values(), loaded.net.state_dict().values()):
        assert torch.equal(a, b)
    assert not list(tmp_path.glob(".*tmp*"))
    # from_checkpoint reads what checkpoint() gives, without a file.
    again = type(policy).from_checkpoint(policy.checkpoint(), size=8)
    np.testing.assert_array_equal(again.action_maps(maps8.obstacles, maps8.goals),
                                  policy.action_maps(maps8.obstacles, maps8.goals))


@pytest.mark.parametrize("kind", ["gppn", "fcn"])
def test_load_refuses_another_size_naming_it(kind, tmp_path):
    policy = tiny_policy(kind)
    path = tmp_path / f"{kind}.pt"
    policy.save(path)
    with pytest.raises(ValueError, match="8x8 maps, not size=16") as exc:
        type(policy).load(path, size=16)
    _one_line_naming(exc, path)
    assert type(policy).load(path).size == 8  # no size asked: the file's


def _damaged(policy: LearnedPolicy, path, change) -> None:
    blob = policy.checkpoint()
    name = next(iter(blob["state_dict"]))
    blob["state_dict"] = {k: (change(v) if k == name else v) for k, v in blob["state_dict"].items()}
    torch.save(blob, path)


@pytest.mark.parametrize("kind", ["gppn", "fcn"])
def test_load_refuses_non_finite_and_implausible_weights(kind, tmp_path):
    policy = tiny_policy(kind)
    cls = type(policy)

    nan = tmp_path / "nan.pt"
    _damaged(policy, nan, lambda w: w.clone().view(-1).index_fill_(0, torch.tensor([0]), float("nan")).view(w.shape))
    with pytest.raises(ValueError, match="non-finite") as exc:
        cls.load(nan, size=8)
    _one_line_naming(exc, nan)

    huge = tmp_path / "huge.pt"
    blob = policy.checkpoint()
    blob["state_dict"] = {k: v * 1e36 for k, v in blob["state_dict"].items()}
    assert all(torch.isfinite(v).all() for v in blob["state_dict"].values())  # finite: a NaN check alone passes it
    torch.save(blob, huge)
    with pytest.raises(ValueError, match="implausible weights") as exc:
        cls.load(huge, size=8)
    _one_line_naming(exc, huge)

    # Just above the bound is refused, at the bound is accepted.
    state = {"w": torch.tensor([MAX_ABS_WEIGHT])}
    check_weights(state, "x")
    with pytest.raises(ValueError, match="implausible"):
        check_weights({"w": torch.tensor([-MAX_ABS_WEIGHT * 1.01])}, "x")
    with pytest.raises(ValueError, match="non-finite"):
        check_weights({"w": torch.tensor([float("-inf")])}, "x")


def test_load_refuses_a_checkpoint_of_another_kind_naming_both(tmp_path):
    path = tmp_path / "gppn.pt"
    tiny_policy("gppn").save(path)
    with pytest.raises(ValueError) as exc:
        FCNPolicy.load(path, size=8)
    message = _one_line_naming(exc, path)
    assert "gridnav.GPPNPolicy" in message and "gridnav.FCNPolicy" in message
    with pytest.raises(ValueError, match="gridnav.VINPolicy"):
        VINPolicy.load(path, size=8)
    fcn_path = tmp_path / "fcn.pt"
    tiny_policy("fcn").save(fcn_path)
    with pytest.raises(ValueError, match="'gridnav.FCNPolicy' checkpoint, not 'gridnav.GPPNPolicy'"):
        GPPNPolicy.load(fcn_path, size=8)


@pytest.mark.parametrize("cls, key, hyper", [
    (GPPNPolicy, "l_h", {"k": 4, "l_h": 10**9, "f": 3}),
    (GPPNPolicy, "k", {"k": 10**9, "l_h": 4, "f": 3}),
    (GPPNPolicy, "f", {"k": 4, "l_h": 4, "f": 10**9 + 1}),
    (FCNPolicy, "width", {"width": 10**9}),
])
def test_huge_metadata_is_refused_before_the_network_is_built(cls, key, hyper, tmp_path, monkeypatch):
    path = tmp_path / "huge_meta.pt"
    meta = {"kind": cls.checkpoint_kind(), "format_version": 1, "size": 8, **hyper}
    torch.save({"metadata": json.dumps(meta), "state_dict": {}}, path)

    def never(**kwargs):
        raise AssertionError(f"the network was built with {kwargs}")

    monkeypatch.setattr(cls, "NETWORK", never)
    started = time.perf_counter()
    with pytest.raises(ValueError, match=f"{key}=") as exc:
        cls.load(path, size=8)
    _one_line_naming(exc, path)
    assert time.perf_counter() - started < 5


@pytest.mark.parametrize("bad, message", [
    ({"l_h": 0}, "l_h=0"), ({"l_h": True}, "l_h=True"), ({"l_h": 4.0}, "l_h=4.0"), ({"l_h": "4"}, "l_h='4'"),
    ({"l_h": None}, "l_h=None"), ({"size": 10}, "10x10"), ({"format_version": 2}, "format_version 2"),
])
def test_bad_metadata_is_refused_naming_the_field(bad, message, tmp_path):
    path = tmp_path / "bad.pt"
    blob = tiny_policy("gppn").checkpoint()
    meta = {**json.loads(blob["metadata"]), **bad}
    torch.save({"metadata": json.dumps(meta), "state_dict": blob["state_dict"]}, path)
    with pytest.raises(ValueError, match=message) as exc:
        GPPNPolicy.load(path, size=8)
    _one_line_naming(exc, path)


def test_weights_of_another_shape_and_damaged_files_are_refused(tmp_path):
    small, big = tmp_path / "small.pt", tmp_path / "big.pt"
    tiny_policy("gppn").save(small)
    blob = torch.load(small, weights_only=True)
    meta = json.loads(blob["metadata"])
    meta["l_h"] = 8  # the weights are l_h=4's
    torch.save({"metadata": json.dumps(meta), "state_dict": blob["state_dict"]}, big)
    with pytest.raises(ValueError, match="do not fit the GPPN") as exc:
        GPPNPolicy.load(big, size=8)
    assert str(big) in str(exc.value)  # one line: see test_weights_of_another_shape_are_refused_in_one_line
    meta["l_h"], meta["f"] = 4, 4  # even kernel: the network itself refuses it
    torch.save({"metadata": json.dumps(meta), "state_dict": blob["state_dict"]}, big)
    with pytest.raises(ValueError, match="GPPN") as exc:
        GPPNPolicy.load(big, size=8)
    _one_line_naming(exc, big)
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(small.read_bytes()[:200])
    with pytest.raises(ValueError, match="not a readable GPPNPolicy checkpoint") as exc:
        GPPNPolicy.load(truncated)
    _one_line_naming(exc, truncated)
    with pytest.raises(ValueError, match="is a directory"):
        GPPNPolicy.load(tmp_path)
    with pytest.raises(FileNotFoundError):
        FCNPolicy.load(tmp_path / "missing.pt")


def test_weights_of_another_shape_are_refused_in_one_line(tmp_path):
    path = tmp_path / "wider.pt"
    blob = tiny_policy("gppn").checkpoint()
    torch.save({"metadata": blob["metadata"].replace('"l_h": 4', '"l_h": 8'), "state_dict": blob["state_dict"]}, path)
    with pytest.raises(ValueError, match="do not fit the GPPN") as exc:
        GPPNPolicy.load(path, size=8)
    _one_line_naming(exc, path)


# -- 3. predict ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["gppn", "fcn"])
def test_predict_single_batch_and_sampled(kind):
    policy = tiny_policy(kind)
    envs = gym.make_vec("GridNav-8x8-v1", num_envs=5, vectorization_mode="sync")
    obs, _ = envs.reset(seed=0)
    envs.close()
    single, state = policy.predict(obs[0])
    assert state is None and np.shape(single) == () and single.dtype == np.int64
    actions, state = policy.predict(obs, deterministic=True)
    assert state is None and actions.shape == (5,) and actions.dtype == np.int64
    assert actions.tolist() == [int(policy.predict(o)[0]) for o in obs]
    torch.manual_seed(0)
    for _ in range(5):
        sampled, _ = policy.predict(obs, deterministic=False)
        assert sampled.shape == (5,) and sampled.dtype == np.int64 and ((0 <= sampled) & (sampled < 8)).all()
        one, _ = policy.predict(obs[0], deterministic=False)
        assert one.shape == () and one.dtype == np.int64 and 0 <= int(one) < 8


@pytest.mark.parametrize("kind", ["gppn", "fcn"])
def test_predict_refuses_malformed_observations(kind):
    policy = tiny_policy(kind)
    with pytest.raises(ValueError, match="trained for 8x8"):
        policy.predict(np.zeros((3, 16, 16), dtype=np.uint8))
    with pytest.raises(ValueError, match=r"\(3, H, W\) or \(B, 3, H, W\)"):
        policy.predict(np.zeros((2, 8, 8), dtype=np.uint8))
    with pytest.raises(ValueError, match="exactly one goal"):
        policy.predict(np.zeros((3, 8, 8), dtype=np.uint8))


def test_repr_and_defaults():
    assert LEARNED_POLICIES == {"gppn": GPPNPolicy, "fcn": FCNPolicy}
    assert issubclass(VINPolicy, LearnedPolicy) and VINPolicy(VIN(3), 8).net.k == 3
    assert repr(tiny_policy("gppn")) == "GPPNPolicy(size=8, k=4, l_h=4, f=3, device=cpu)"
    assert repr(tiny_policy("fcn")) == "FCNPolicy(size=8, width=4, device=cpu)"
    assert GPPNPolicy.network_for(8, l_h=4).hyperparameters() == {"k": 8, "l_h": 4, "f": 3}
    assert FCNPolicy.network_for(16).hyperparameters() == {"width": 48}
    with pytest.raises(ValueError, match="f must be odd"):
        GPPN(k=4, l_h=4, f=4)


# -- 4. training -------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["gppn", "fcn"])
def test_tiny_training_run_writes_a_checkpoint_that_loads(kind, tmp_path, train_maps):
    maps, val_maps = train_maps
    out = tmp_path / f"{kind}.pt"
    config = VINTrainConfig(size=8, network=kind, **TINY_TRAIN[kind], epochs=2, maps_per_batch=8,
                            out=str(out), progress=False)
    policy = train_vin(config, maps, val_maps)
    cls = TINY[kind][0]
    assert type(policy) is cls and out.is_file()
    assert [r["epoch"] for r in policy.metadata["history"]] == [1, 2]
    assert policy.metadata["training"]["network"] == kind
    loaded = cls.load(out, size=8)
    assert loaded.net.hyperparameters() == TINY[kind][1]().hyperparameters()
    np.testing.assert_array_equal(loaded.action_maps(val_maps.obstacles, val_maps.goals),
                                  policy.action_maps(val_maps.obstacles, val_maps.goals))
    assert loaded.metadata["validation"] == json.loads(json.dumps(policy.metadata["validation"]))


@pytest.mark.parametrize("settings, message", [
    (dict(network="fcn", kernel=3), "kernel does not apply to network 'fcn'"),
    (dict(network="fcn", k=4), "k does not apply to network 'fcn'"),
    (dict(network="vin", width=4), "width does not apply to network 'vin'"),
    (dict(network="bogus"), "network must be one of"),
    (dict(network="gppn", kernel=4), "kernel must be odd"),
    (dict(network="gppn", width=0), "width"),
    (dict(network="gppn", adversarial=True), "adversarial training is for the VIN"),
])
def test_training_config_names_the_bad_field(settings, message):
    with pytest.raises(ValueError, match=message):
        VINTrainConfig(size=8, **settings).validate()


def test_gppn_resume_gives_the_weights_of_an_uninterrupted_run(tmp_path, train_maps, monkeypatch, interrupt_on):
    """As tests/agents/test_vin.py's resume test: interrupt a run during epoch 2 (its state after epoch 1 is on
    disk), resume it with the same settings, and get the uninterrupted run's weights bit for bit."""
    maps, val_maps = train_maps
    common = dict(size=8, network="gppn", **TINY_TRAIN["gppn"], maps_per_batch=8, epochs=2, progress=False)
    full = train_vin(VINTrainConfig(out=str(tmp_path / "full.pt"), **common), maps, val_maps)

    real_evaluate = interrupt_on(training, "evaluate_vin", 2)
    with pytest.raises(KeyboardInterrupt):
        train_vin(VINTrainConfig(out=str(tmp_path / "resumed.pt"), **common), maps, val_maps)
    assert not (tmp_path / "resumed.pt").exists() and (tmp_path / "resumed.pt.state").is_file()
    monkeypatch.setattr(training, "evaluate_vin", real_evaluate)
    resumed = train_vin(VINTrainConfig(out=str(tmp_path / "resumed.pt"), resume=True, **common), maps, val_maps)
    assert type(resumed) is GPPNPolicy
    for (name, a), b in zip(full.net.state_dict().items(), resumed.net.state_dict().values()):
        assert torch.equal(a, b), name
    assert [r["epoch"] for r in resumed.metadata["history"]] == [1, 2]
    full_state, resumed_state = (torch.load(tmp_path / f"{n}.pt.state", weights_only=True) for n in ("full", "resumed"))
    for name, a in full_state["model"].items():  # the last epoch's weights and optimizer, not only the kept ones
        assert torch.equal(a, resumed_state["model"][name]), name
    assert full_state["optimizer"]["state"].keys() == resumed_state["optimizer"]["state"].keys()
    for i, slots in full_state["optimizer"]["state"].items():
        for slot, value in slots.items():
            assert torch.equal(torch.as_tensor(value), torch.as_tensor(resumed_state["optimizer"]["state"][i][slot]))

    # epochs shapes the run (the learning-rate stages): a 1-epoch run is not continued as a 2-epoch one.
    one = {**common, "epochs": 1}
    train_vin(VINTrainConfig(out=str(tmp_path / "one.pt"), **one), maps, val_maps)
    with pytest.raises(ValueError, match="epochs") as exc:
        train_vin(VINTrainConfig(out=str(tmp_path / "one.pt"), resume=True, **common), maps, val_maps)
    assert "\n" not in str(exc.value)

    # The network's shape is part of the run: resuming it as another network is refused, naming what differs.
    other = {**common, "width": 8}
    with pytest.raises(ValueError, match="width"):
        train_vin(VINTrainConfig(out=str(tmp_path / "resumed.pt"), resume=True, **other), maps, val_maps)


def test_training_from_an_init_checkpoint(tmp_path, train_maps):
    maps, val_maps = train_maps
    init = tmp_path / "init.pt"
    start = tiny_policy("fcn")
    start.save(init)
    with pytest.raises(ValueError, match="init"):  # another shape: refused, naming the init
        train_vin(VINTrainConfig(size=8, network="fcn", width=8, epochs=1, init=str(init), progress=False,
                                 out=str(tmp_path / "wide.pt")), maps, val_maps)
    tuned = train_vin(VINTrainConfig(size=8, network="fcn", width=4, epochs=1, init=str(init), progress=False,
                                     out=str(tmp_path / "tuned.pt")), maps, val_maps)
    assert type(tuned) is FCNPolicy and tuned.metadata["training"]["init"] == str(init)


# -- 5. the CLI --------------------------------------------------------------------------------------
def test_cli_train_fcn_writes_its_checkpoint(tmp_path, capsys):
    out = tmp_path / "fcn.pt"
    code, err = _cli(["train", "fcn", "--size", "8", "--maps", "30", "--epochs", "1", "--width", "4",
                      "--threads", "1", "--out", str(out), "--quiet"], capsys)
    assert code == 0, err
    policy = FCNPolicy.load(out, size=8)
    assert policy.net.hyperparameters() == {"width": 4}
    training_meta = policy.metadata["training"]
    assert training_meta["network"] == "fcn" and training_meta["maps"]["count"] == 30
    assert tuple(training_meta["lr_stages"]) == (0.005, 0.003, 0.002, 0.001)  # the planners' rates, not the VIN's


@pytest.mark.parametrize("argv, name", [
    (["train", "gppn", "--kernel", "4"], "kernel"),
    (["train", "fcn", "--kernel", "3"], "--kernel"),
    (["train", "vin", "--width", "4"], "--width"),
    (["train", "gppn", "--width", "0"], "--width"),
])
def test_cli_refuses_bad_architecture_options_in_one_line(argv, name, tmp_path, capsys):
    started = time.perf_counter()
    code, err = _cli([*argv, "--size", "8", "--maps", "30", "--epochs", "1", "--quiet",
                      "--out", str(tmp_path / "x.pt")], capsys)
    lines = err.strip().splitlines()
    assert code == 2 and "error:" in lines[-1] and name in lines[-1], err
    assert not (tmp_path / "x.pt").exists()
    assert time.perf_counter() - started < 10


def test_cli_gppn_kernel_error_is_a_single_line(tmp_path, capsys):
    code, err = _cli(["train", "gppn", "--size", "8", "--kernel", "4", "--out", str(tmp_path / "g.pt"),
                      "--quiet"], capsys)
    assert code == 2 and err.strip() == "gridnav: error: kernel must be odd (the update keeps the map's shape), got 4"


# -- 6. victims --------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["gppn", "fcn"])
def test_load_victim_file_loads_a_learned_planner(kind, tmp_path, maps8):
    policy = tiny_policy(kind)
    path = tmp_path / f"{kind}.pt"
    policy.save(path)
    victim = load_victim_file(kind, str(path), 8)
    assert type(victim) is type(policy)
    np.testing.assert_array_equal(victim.plan_arrays(maps8)[0], policy.plan_arrays(maps8)[0])
    with pytest.raises(ValueError, match="not size=16"):
        load_victim_file(kind, str(path), 16)
    other = "fcn" if kind == "gppn" else "gppn"
    with pytest.raises(ValueError, match=f"not 'gridnav.{LEARNED_POLICIES[other].__name__}'"):
        load_victim_file(other, str(path), 8)


def test_the_gppn_runs_its_lstm_cell_on_whole_maps_as_nn_lstmcell_would():
    """GPPN.hidden_map's channels-first LSTM is nn.LSTMCell at every cell: checked in float64, cell by cell."""
    net = GPPN(k=6, l_h=5, f=3).double()
    x = torch.zeros(3, 2, 8, 8, dtype=torch.float64)
    x[:, 0] = torch.from_numpy(gridnav_env.generate_maps(3, 8, seed=2).obstacles)
    x[:, 1, 3, 4] = 10.0
    hid = net.hid(x)

    def rows(t):  # (B, C, H, W) -> (B*H*W, C)
        return t.permute(0, 2, 3, 1).reshape(-1, t.shape[1])

    h, c = rows(net.h0(hid)), rows(net.c0(hid))
    for _ in range(net.k - 1):
        h, c = net.lstm(rows(net.conv(h.view(3, 8, 8, 5).permute(0, 3, 1, 2))), (h, c))
    expected = h.view(3, 8, 8, 5).permute(0, 3, 1, 2)
    torch.testing.assert_close(net.hidden_map(x), expected, rtol=1e-12, atol=1e-12)


#: The least success a shipped planner must keep on the VIN authors' test set (measured minus a margin; the exact
#: figures are on docs/results/leaderboard.md).
SHIPPED_FLOOR = {("fcn", 28): 0.89, ("fcn", 16): 0.97, ("fcn", 8): 0.99, ("gppn", 28): 0.77, ("gppn", 16): 0.93,
                 ("gppn", 8): 0.98}


@pytest.mark.parametrize("model", [m for kind in ("gppn", "fcn") for m in registry.shipped_models(kind)],
                         ids=lambda m: f"{m.kind}-{m.size}")
def test_shipped_planners_load_as_their_kind_and_navigate(model):
    cls = LEARNED_POLICIES[model.kind]
    policy = cls.pretrained(model.size)
    assert model.matches() and type(policy) is cls and policy.size == model.size
    assert policy.metadata["training"]["network"] == model.kind
    assert policy.net.hyperparameters() == cls.DEFAULTS[model.size]
    authors = evaluate_vin(policy, vin_author_test_set(model.size))
    assert authors["success"] >= SHIPPED_FLOOR[(model.kind, model.size)]
    assert load_victim_file(model.kind, "", model.size).net.hyperparameters() == cls.DEFAULTS[model.size]
