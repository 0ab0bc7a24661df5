"""Victims as users bring them: their own SB3 / rl-zoo3 model files, and their own ``predict`` classes.

Item 4: a model trained and saved with plain Stable-Baselines3 (PPO, A2C, DQN; MlpPolicy or CnnPolicy; any
net_arch, activation, optimizer, schedule) or by rl-zoo3 from ``hyperparams/ppo.yml`` is a victim by file
(``victim="ppo:PATH"``), loaded without unpickling and acting exactly as the model that was saved; crafted
files are still refused without running anything. Item 5: a custom victim whose ``predict`` takes no
``deterministic`` is accepted, and one that returns the wrong shape gets a one-line error.
"""

from __future__ import annotations

import base64
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import cloudpickle
import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec
from stable_baselines3 import A2C, DQN, PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, CombinedExtractor, NatureCNN

import gridnav_env  # noqa: F401  (registers the ids)
from agents.baselines import load_baseline_file
from agents.features import GridNavCNN
from agents.sb3_files import POLICY_KWARGS_CLASSES, UnsafeModelError, restricted_loads
from attacks import ObstacleAttackWrapper, VectorObstacleAttack
from gridnav.studies.quality import parse_victim
from gridnav_env import GridNavEnv, generate_maps

ID = "GridNav-8x8-v1"
ROOT = Path(__file__).resolve().parents[2]
ALGOS = {"ppo": PPO, "a2c": A2C, "dqn": DQN}
SMALL = {"ppo": dict(n_steps=64, batch_size=64, n_epochs=1), "a2c": dict(n_steps=8),
         "dqn": dict(learning_starts=64, buffer_size=10_000)}


@pytest.fixture(autouse=True)
def _one_thread():
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


def observations(n_maps: int = 40, per_map: int = 5, seed: int = 0) -> np.ndarray:
    """GridNav observations of ``n_maps`` maps with the agent on ``per_map`` free cells of each (200 by default)."""
    env, rng, out = GridNavEnv(size=8), np.random.default_rng(seed), []
    for grid_map in generate_maps(n_maps, 8, seed=seed):
        obs, _ = env.reset(options={"map": grid_map})
        free = np.argwhere((obs[0] == 0) & (obs[1] == 0))
        for r, c in free[rng.choice(len(free), size=min(per_map, len(free)), replace=False)]:
            moved = obs.copy()
            moved[2] = 0
            moved[2, r, c] = 1
            out.append(moved)
    return np.stack(out)


def train_and_save(tmp_path: Path, algo: str, policy: str = "MlpPolicy", **kwargs):
    """What a user does: train a small model on the registered env and ``model.save`` it."""
    model = ALGOS[algo](policy, make_vec_env(ID, n_envs=2, seed=0), seed=0, **{**SMALL[algo], **kwargs})
    model.learn(256)
    path = tmp_path / "m.zip"
    model.save(path)
    return model, path


def assert_victim_acts_as(model, victim: str) -> None:
    """The victim the wrapper loads from ``victim`` acts as ``model``: same weights, same greedy actions, same
    clean paths and attacks."""
    by_file = ObstacleAttackWrapper(gym.make(ID), victim=victim, n_obstacles=2)
    by_object = ObstacleAttackWrapper(gym.make(ID), victim=model, n_obstacles=2)
    loaded = by_file.victim.policy
    assert type(loaded) is type(model) and type(loaded.policy) is type(model.policy)
    ours, theirs = loaded.policy.state_dict(), model.policy.state_dict()
    assert ours.keys() == theirs.keys() and all(torch.equal(ours[k], theirs[k]) for k in theirs)
    obs = observations()
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    for seed in range(3):
        assert by_file.reset(seed=seed)[1]["attack"] == by_object.reset(seed=seed)[1]["attack"]


# -- item 4: SB3 files as victims ----------------------------------------------------------------------
@pytest.mark.parametrize("algo", ["ppo", "a2c", "dqn"])
def test_a_plain_sb3_model_saved_by_the_user_is_a_victim_by_file(tmp_path, algo):
    model, path = train_and_save(tmp_path, algo)
    assert_victim_acts_as(model, f"{algo}:{path}")


@pytest.mark.parametrize("algo, policy_kwargs", [
    ("ppo", dict(net_arch=[32, 32], activation_fn=torch.nn.ReLU)),
    ("a2c", dict(net_arch=dict(pi=[32], vf=[16]), activation_fn=torch.nn.ELU, optimizer_class=torch.optim.AdamW,
                 optimizer_kwargs=dict(betas=(0.8, 0.99), weight_decay=1e-4))),
    ("dqn", dict(net_arch=[32], activation_fn=torch.nn.LeakyReLU, normalize_images=False)),
])
def test_net_arch_activation_and_optimizer_of_the_user_are_rebuilt(tmp_path, algo, policy_kwargs):
    model, path = train_and_save(tmp_path, algo, policy_kwargs=policy_kwargs)
    assert_victim_acts_as(model, f"{algo}:{path}")
    loaded = load_baseline_file(algo, path)
    assert type(loaded.policy.optimizer) is type(model.policy.optimizer)
    assert loaded.policy_kwargs == model.policy_kwargs


@pytest.mark.parametrize("algo", ["ppo", "dqn"])
def test_cnn_policy_with_an_extractor_that_fits_gridnav_is_a_victim(tmp_path, algo):
    # SB3's default NatureCNN needs images of at least 36x36 (and 0..255 bounds): at 8, 16 and 28 SB3 itself
    # refuses CnnPolicy with it, so a CnnPolicy on GridNav has an extractor of its own, such as GridNavCNN.
    kwargs = dict(features_extractor_class=GridNavCNN, features_extractor_kwargs=dict(features_dim=32),
                  normalize_images=False)
    model, path = train_and_save(tmp_path, algo, "CnnPolicy", policy_kwargs=kwargs)
    assert type(model.policy).__name__ in ("ActorCriticCnnPolicy", "CnnPolicy")
    assert_victim_acts_as(model, f"{algo}:{path}")


def test_the_allowlist_reads_sb3s_extractors_and_nothing_that_calls():
    kwargs = dict(features_extractor_class=NatureCNN, features_extractor_kwargs=dict(features_dim=64),
                  activation_fn=torch.nn.Tanh, optimizer_class=torch.optim.RMSprop)
    names = {(c.__module__, c.__qualname__): c for c in POLICY_KWARGS_CLASSES}
    assert restricted_loads(cloudpickle.dumps(kwargs), names) == kwargs
    assert restricted_loads(cloudpickle.dumps({"c": CombinedExtractor}), names) == {"c": CombinedExtractor}
    with pytest.raises(UnsafeModelError, match="REDUCE"):  # an instance is built by a call: refused unread
        restricted_loads(cloudpickle.dumps({"activation_fn": torch.nn.ReLU()}), names)
    with pytest.raises(UnsafeModelError, match="collections.OrderedDict.*allowed: .*GridNavCNN"):
        restricted_loads(cloudpickle.dumps({"x": __import__("collections").OrderedDict}), names)


def test_schedules_are_read_as_inference_needs(tmp_path):
    zoo_utils = pytest.importorskip("rl_zoo3.utils")
    # rl-zoo3's "lin_3e-4" / "lin_0.2": SimpleLinearSchedule objects, pickled; rebuilt as LinearSchedule(x, 0, 1).
    model, path = train_and_save(tmp_path, "ppo", learning_rate=zoo_utils.SimpleLinearSchedule(3e-4),
                                 clip_range=zoo_utils.SimpleLinearSchedule(0.2))
    assert_victim_acts_as(model, f"ppo:{path}")
    loaded = load_baseline_file("ppo", path)
    assert loaded.lr_schedule(0.5) == pytest.approx(1.5e-4) and loaded.clip_range(0.5) == pytest.approx(0.1)
    # The closure of SB3's docs (a pickled function): never read; the rate the optimizer last used.
    (tmp_path / "closure").mkdir()
    model, path = train_and_save(tmp_path / "closure", "a2c", learning_rate=lambda progress: 1e-4 + 9e-4 * progress)
    assert_victim_acts_as(model, f"a2c:{path}")
    loaded = load_baseline_file("a2c", path)
    rate = model.policy.optimizer.param_groups[0]["lr"]  # the last update's: progress 0
    assert rate == pytest.approx(1e-4) and loaded.learning_rate == rate and loaded.lr_schedule(1.0) == rate


@pytest.mark.slow
def test_a_model_trained_by_rl_zoo3_from_the_shipped_hyperparameters_is_a_victim(tmp_path):
    pytest.importorskip("rl_zoo3")
    cmd = [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", ID, "--gym-packages", "gridnav_env",
           "--conf-file", str(ROOT / "hyperparams" / "ppo.yml"), "-n", "256", "--eval-freq", "-1",
           "--log-folder", str(tmp_path), "--seed", "0", "-params", "n_envs:2", "n_steps:64", "batch_size:64",
           "n_epochs:1"]
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    (path,) = (tmp_path / "ppo").glob(f"{ID}_*/{ID}.zip")
    data = json.loads(zipfile.ZipFile(path).read("data"))
    assert data["learning_rate"][":type:"].endswith("ConstantSchedule'>")  # what the old loader refused
    reference = PPO.load(path, device="cpu")  # SB3's own, unpickling load of a file made here
    assert_victim_acts_as(reference, f"ppo:{path}")
    assert load_baseline_file("ppo", path).lr_schedule(0.3) == pytest.approx(3e-4)


def test_a_victim_by_file_in_sb3_code(tmp_path):
    model, path = train_and_save(tmp_path, "a2c")
    venv = make_vec_env(ID, n_envs=2, seed=1, wrapper_class=ObstacleAttackWrapper,
                        wrapper_kwargs=dict(victim=f"a2c:{path}", n_obstacles=1))
    venv.reset()
    assert all(len(info["attack"]["cells"]) == 1 for info in venv.reset_infos)
    rewards, _ = evaluate_policy(model, venv, n_eval_episodes=2, return_episode_rewards=True)
    assert len(rewards) == 2
    env = ObstacleAttackWrapper(gym.make(ID), victim=f"a2c:{path}")  # a named victim: the spec is JSON
    remade = gym.make(EnvSpec.from_json(env.spec.to_json()))
    assert remade.reset(seed=0)[1]["attack"] == env.reset(seed=0)[1]["attack"]
    assert parse_victim(f"a2c:{path}") == ("a2c", str(path))


def test_wrong_algorithm_names_and_missing_files_are_explained(tmp_path):
    _, path = train_and_save(tmp_path, "ppo")
    with pytest.raises(ValueError, match=r"is an SB3 PPO model, not A2C: load it with kind='ppo'"):
        ObstacleAttackWrapper(gym.make(ID), victim=f"a2c:{path}")
    with pytest.raises(ValueError, match=r"needs a model file: no A2C model is shipped; pass 'a2c:PATH'"):
        ObstacleAttackWrapper(gym.make(ID), victim="a2c")
    with pytest.raises(ValueError, match=r"not a known name.*'a2c:PATH'"):
        ObstacleAttackWrapper(gym.make(ID), victim=f"sac:{path}")
    with pytest.raises(ValueError, match=r"kind must be one of \['a2c', 'dqn', 'ppo'\], got 'sac'"):
        load_baseline_file("sac", path)


def test_multi_input_policy_is_refused_for_its_dict_observations(tmp_path):
    def as_dict(env):
        space = spaces.Dict({"grid": env.observation_space})
        return gym.wrappers.TransformObservation(env, lambda obs: {"grid": obs}, space)

    model = PPO("MultiInputPolicy", make_vec_env(ID, n_envs=2, wrapper_class=as_dict), n_steps=64, batch_size=64,
                n_epochs=1).learn(128)
    model.save(tmp_path / "m.zip")
    with pytest.raises(ValueError, match=r"Dict'> observations.*MultiInputPolicy needs Dict observations"):
        ObstacleAttackWrapper(gym.make(ID), victim=f"ppo:{tmp_path / 'm.zip'}")


# -- item 4: what stays refused ----------------------------------------------------------------------------
class MyExtractor(BaseFeaturesExtractor):
    """A user's own extractor: code the loader would have to import and run, so it is refused."""

    def __init__(self, observation_space, features_dim: int = 16) -> None:
        super().__init__(observation_space, features_dim)
        self.linear = torch.nn.Linear(int(np.prod(observation_space.shape)), features_dim)

    def forward(self, obs):
        return self.linear(obs.flatten(1))


class _Payload:
    """Unpickling this creates ``marker``: the code a hostile file would run."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').write('pwned')",))


def rewrite(src: Path, dst: Path, edit) -> Path:
    """Copy an SB3 zip, editing its JSON ``data``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for name in zin.namelist():
            blob = zin.read(name)
            if name == "data":
                data = json.loads(blob)
                edit(data)
                blob = json.dumps(data).encode()
            zout.writestr(name, blob)
    return dst


def test_a_users_own_extractor_class_is_refused(tmp_path):
    _, path = train_and_save(tmp_path, "ppo", policy_kwargs=dict(features_extractor_class=MyExtractor))
    with pytest.raises(UnsafeModelError, match=r"policy_kwargs refers to .*MyExtractor, which is not allowed"):
        ObstacleAttackWrapper(gym.make(ID), victim=f"ppo:{path}")


def test_crafted_pickles_are_refused_or_replaced_and_never_run(tmp_path):
    marker = tmp_path / "pwned"
    payload = base64.b64encode(cloudpickle.dumps(_Payload(marker))).decode()
    _, ppo = train_and_save(tmp_path, "ppo")
    (tmp_path / "dqn").mkdir()
    _, dqn = train_and_save(tmp_path / "dqn", "dqn")

    def swap(field):
        return lambda d: d[field].update({":serialized:": payload})

    # Read by the restricted unpickler: refused, by instruction (REDUCE, which policy_kwargs never needs) or by
    # name (train_freq may call SB3's TrainFreq and TrainFrequencyUnit, nothing else).
    crafted = rewrite(ppo, tmp_path / "kwargs.zip", swap("policy_kwargs"))
    with pytest.raises(UnsafeModelError, match=r"policy_kwargs holds pickle instructions \['REDUCE'\]"):
        load_baseline_file("ppo", crafted)
    crafted = rewrite(dqn, tmp_path / "freq.zip", swap("train_freq"))
    with pytest.raises(UnsafeModelError, match=r"train_freq refers to builtins.exec, which is not allowed here; "
                                               r"allowed: TrainFreq, TrainFrequencyUnit"):
        load_baseline_file("dqn", crafted)
    # A pickled learning rate that is a function: never read, the optimizer's rate instead.
    crafted = rewrite(ppo, tmp_path / "rate.zip",
                      lambda d: d.update(learning_rate={":type:": "<class 'function'>", ":serialized:": payload}))
    assert load_baseline_file("ppo", crafted).learning_rate == pytest.approx(3e-4)
    # Classes are named by their plain fields: one outside the allowlist is refused.
    def pickled_class(module, name):
        return {":type:": "<class 'abc.ABCMeta'>", ":serialized:": payload, "__module__": module,
                "__init__": f"<function {name}.__init__ at 0x7f0000000000>"}

    crafted = rewrite(ppo, tmp_path / "policy.zip", lambda d: d.update(
        policy_class=pickled_class("sb3_contrib.ppo_mask.policies", "MaskableActorCriticPolicy")))
    with pytest.raises(UnsafeModelError, match=r"policy class sb3_contrib.ppo_mask.policies.MaskableActorCriticPolicy; "
                                               r"an SB3 PPO model's is one of .*ActorCriticPolicy"):
        load_baseline_file("ppo", crafted)
    crafted = rewrite(ppo, tmp_path / "buffer.zip", lambda d: d.update(rollout_buffer_class=pickled_class("x", "Y")))
    with pytest.raises(UnsafeModelError, match=r"rollout_buffer_class x.Y; allowed: RolloutBuffer"):
        load_baseline_file("ppo", crafted)
    assert not marker.exists()


# -- item 5: custom victims ----------------------------------------------------------------------------------
class North:
    """A user's victim written without SB3's extra arguments: always step north."""

    def predict(self, obs):
        return np.zeros(len(obs), dtype=np.int64), None


class NorthSB3:
    """The same victim with SB3's signature."""

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        return np.zeros(len(obs), dtype=np.int64), state


def test_a_custom_victim_without_deterministic_is_accepted():
    plain = ObstacleAttackWrapper(gym.make(ID), victim=North(), n_obstacles=2)
    sb3 = ObstacleAttackWrapper(gym.make(ID), victim=NorthSB3(), n_obstacles=2)
    for seed in range(3):
        (_, info), (_, ref) = plain.reset(seed=seed), sb3.reset(seed=seed)
        assert info["attack"] == ref["attack"] and len(info["attack"]["cells"]) == 2
        path = info["attack"]["clean_path"]
        assert all(b[0] in (a[0], a[0] - 1) and b[1] == a[1] for a, b in zip(path, path[1:]))  # north, or blocked
    envs = VectorObstacleAttack(gym.make_vec(ID, num_envs=4, pool_size=64), victim=North(), n_obstacles=1)
    _, info = envs.reset(seed=0)
    assert [len(cells) for cells in info["attack"]["cells"]] == [1, 1, 1, 1]


def test_deterministic_is_passed_where_predict_takes_it():
    class Recording:
        def __init__(self):
            self.calls = []

        def predict(self, obs, **kwargs):
            self.calls.append(kwargs)
            return np.ones((len(obs), 1), dtype=np.int32), None  # (B, 1) ints are fine too

    victim = Recording()
    env = ObstacleAttackWrapper(gym.make(ID), victim=victim)
    env.reset(seed=0)
    assert victim.calls and all(call == {"deterministic": True} for call in victim.calls)


@pytest.mark.parametrize("actions, message", [
    (lambda n: np.zeros((n, 2), dtype=np.int64), r"of shape \({n}, 2\) and dtype int64 for {n} observations; "
                                                 r"allowed: ints in 0\.\.7 of shape \({n},\) or \({n}, 1\)"),
    (lambda n: np.zeros(n), r"of shape \({n},\) and dtype float64"),
    (lambda n: np.full(n, 8), r"\[8\]; allowed: ints in 0\.\.7"),
])
def test_a_custom_victim_with_wrong_actions_gets_a_one_line_error(actions, message):
    class Wrong:
        def predict(self, obs):
            return actions(len(obs)), None

    with pytest.raises(ValueError, match=r"victim Wrong\.predict returned actions " + message.format(n=1)) as info:
        ObstacleAttackWrapper(gym.make(ID), victim=Wrong()).reset(seed=0)
    assert "\n" not in str(info.value)
    envs = VectorObstacleAttack(gym.make_vec(ID, num_envs=4, pool_size=64), victim=Wrong())
    with pytest.raises(ValueError, match=message.format(n=4)):
        envs.reset(seed=0)


def test_a_predict_that_cannot_take_a_batch_or_returns_no_state_is_explained():
    class NeedsState:
        def predict(self, obs, state):
            return np.zeros(len(obs), dtype=np.int64), state

    class BareActions:
        def predict(self, obs, deterministic=True):
            return np.zeros(len(obs), dtype=np.int64)

    with pytest.raises(TypeError, match=r"victim NeedsState\.predict\(obs, state\) cannot be called as "
                                        r"predict\(observation\)"):
        ObstacleAttackWrapper(gym.make(ID), victim=NeedsState())
    with pytest.raises(ValueError, match=r"BareActions\.predict must return \(actions, state\).*got ndarray"):
        ObstacleAttackWrapper(gym.make(ID), victim=BareActions()).reset(seed=0)


# -- the one door: a user's own classes, files that are not model files ---------------------------------------------
def test_a_users_own_extractor_pickled_by_value_is_named_with_the_fix(tmp_path):
    # A class defined in a script or notebook (``__main__``) is pickled by value: a call (REDUCE) that is refused
    # unread; the message names the class from the plain fields beside the blob and says how to attack the model.
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        _, path = train_and_save(tmp_path, "ppo", policy_kwargs=dict(features_extractor_class=MyExtractor))
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    with pytest.raises(UnsafeModelError, match=r"pickle instructions .*REDUCE") as info:
        ObstacleAttackWrapper(gym.make(ID), victim=f"ppo:{path}")
    message = str(info.value)
    assert "features_extractor_class=" in message and "MyExtractor" in message and "\n" not in message
    assert "PPO.load(path, custom_objects=...)" in message and "pass the model object as the victim" in message


@pytest.mark.parametrize("make, what", [
    (lambda p: p.mkdir(), "is a directory"),
    (lambda p: __import__("os").mkfifo(p), "is a FIFO"),
    (None, "is a character device"),
])
def test_a_model_path_that_is_no_regular_file_says_what_it_is(tmp_path, make, what):
    from agents.models import ModelRef, load_model
    path = Path("/dev/zero") if make is None else tmp_path / "m.zip"
    if make is not None:
        make(path)
    for kind in ("ppo", "vin"):
        with pytest.raises(ValueError, match=f"{what}, not a") as info:
            ModelRef(kind, 8, path=path).check()
        assert "does not exist" not in str(info.value)
        with pytest.raises(ValueError, match=what):
            load_model(ModelRef(kind, 8, path=path))
