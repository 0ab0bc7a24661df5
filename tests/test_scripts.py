"""The ordinary RL script, run as a user runs it: a fresh interpreter that trains or plans first, then forks.

Each scenario is a script file run by a new Python process (so the parent's torch threads, numba kernels
and SB3 state are those of a real script, not of the test session), killed if it hangs.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import numpy as np
import pytest

from agents import VINPolicy
from agents.vi_kernel import KernelWeights, greedy_action_maps
from gridnav_env.datasets import generate_maps

pytest.importorskip("numba")

#: Seconds a scenario may take before it counts as hung (each takes a few seconds).
HANG_SECONDS = 150

START_METHODS = ("fork", "forkserver", "spawn")


def _run_script(tmp_path: Path, code: str, *args: str) -> str:
    script = tmp_path / "script.py"
    script.write_text(textwrap.dedent(code))
    try:
        done = subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True,
                              timeout=HANG_SECONDS, cwd=Path(__file__).resolve().parents[1])
    except subprocess.TimeoutExpired:
        pytest.fail(f"the script hung (killed after {HANG_SECONDS} s) with {args}")
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout


_AFTER_TORCH_KERNEL_AND_SB3 = """
import sys
import gymnasium as gym
import gridnav_env
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import SubprocVecEnv
from agents import VINPolicy
from attacks import ObstacleAttackWrapper
from gridnav_env.datasets import generate_maps


def attacked():
    return ObstacleAttackWrapper(gym.make("GridNav-8x8-v1"), victim="vin", n_obstacles=2)


if __name__ == "__main__":
    method = sys.argv[1]
    # What an RL script does first: train a model, plan with the VIN (the numba kernel and torch on 2 threads).
    model = PPO("MlpPolicy", make_vec_env("GridNav-8x8-v1", n_envs=2), n_steps=256, batch_size=64).learn(512)
    VINPolicy.pretrained(8).plan(generate_maps(64, size=8, seed=1))

    venv = gym.vector.AsyncVectorEnv([attacked, attacked], context=method)
    obs, info = venv.reset(seed=0)
    assert obs.shape == (2, 3, 8, 8) and len(info["attack"]["cells"]) == 2
    venv.step(venv.action_space.sample())
    venv.close()

    sb3 = make_vec_env("GridNav-8x8-v1", n_envs=2, wrapper_class=ObstacleAttackWrapper,
                       wrapper_kwargs=dict(victim=model, n_obstacles=1, strategy="learned"),
                       vec_env_cls=SubprocVecEnv, vec_env_kwargs=dict(start_method=method))
    mean, _ = evaluate_policy(model, sb3, n_eval_episodes=4)
    sb3.close()
    print("ok", method, mean)
"""


@pytest.mark.parametrize("method", START_METHODS)
def test_vector_envs_after_torch_the_kernel_and_sb3(tmp_path, method):
    """AsyncVectorEnv and SubprocVecEnv of attacked envs, after the parent trained PPO and planned with the VIN;
    the SB3 workers run a torch victim and the learned detector (torch) on every reset."""
    assert f"ok {method}" in _run_script(tmp_path, _AFTER_TORCH_KERNEL_AND_SB3, method)


def test_torch_runs_in_a_child_forked_after_torch_used_two_threads(tmp_path):
    """torch's OpenMP pool does not survive a fork; importing agents makes forked children use one thread."""
    out = _run_script(tmp_path, """
        import multiprocessing as mp
        import torch
        import torch.nn.functional as F
        import agents

        def work(queue):
            x = torch.randn(256, 10, 28, 28)
            queue.put((torch.get_num_threads(), float(F.conv2d(x, torch.ones(10, 10, 3, 3), padding=1).mean())))

        if __name__ == "__main__":
            torch.set_num_threads(2)
            x = torch.randn(256, 10, 28, 28)
            for _ in range(3):
                F.conv2d(x, torch.ones(10, 10, 3, 3), padding=1)
            queue = mp.get_context("fork").Queue()
            child = mp.get_context("fork").Process(target=work, args=(queue,))
            child.start()
            child.join(60)
            assert not child.is_alive(), "the forked child hung in torch"
            threads, _ = queue.get(timeout=5)
            print("child threads", threads, "parent threads", torch.get_num_threads())
    """)
    assert "child threads 1 parent threads 2" in out


def test_the_kernel_is_safe_to_call_from_many_threads():
    """User threads (a ThreadPoolExecutor of evaluations, say) plan at once: every call gets its own result."""
    maps = generate_maps(40, 16, seed=3)
    weights = KernelWeights.from_vin(VINPolicy.pretrained(16).vin)
    expected = greedy_action_maps(maps.obstacles, maps.goals, weights, threads=1)
    results: dict[int, np.ndarray] = {}

    def plan(i: int) -> None:
        lo = i % 8
        results[i] = greedy_action_maps(maps.obstacles[lo:], maps.goals[lo:], weights, threads=2)

    threads = [threading.Thread(target=plan, args=(i,)) for i in range(12)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(results) == 12
    for i, actions in results.items():
        assert np.array_equal(actions, expected[i % 8:]), i


def test_planning_leaves_the_users_torch_threads_alone(tmp_path):
    """numba's OpenMP layer used to share torch's pool and set it to every core after one plan, so a script's
    ``torch.set_num_threads(1)`` silently became 2 (and a VIN run's epochs after the first validation ran on
    two threads, which made ``train vin --resume`` differ from an uninterrupted run)."""
    out = _run_script(tmp_path, """
        import torch
        from agents import VINPolicy
        from gridnav_env.datasets import generate_maps

        for threads in (1, 2):
            torch.set_num_threads(threads)
            VINPolicy.pretrained(8).plan(generate_maps(64, 8, seed=0))
            print("threads", threads, torch.get_num_threads())
    """)
    assert "threads 1 1" in out and "threads 2 2" in out


@pytest.mark.slow
def test_train_vin_killed_after_an_epoch_resumes_to_the_weights_of_an_uninterrupted_run(tmp_path):
    """Where the probe killed: SIGKILL once epoch 1's state is on disk, then ``--resume`` in a new process."""
    import signal
    import time

    import torch

    def command(out: Path, *extra: str) -> list[str]:
        return [sys.executable, "-m", "gridnav", "train", "vin", "--size", "8", "--epochs", "2", "--maps", "8000",
                "--quiet", "--out", str(out), *extra]

    root = Path(__file__).resolve().parents[1]
    whole, killed = tmp_path / "whole.pt", tmp_path / "killed.pt"
    subprocess.run(command(whole), check=True, capture_output=True, timeout=HANG_SECONDS, cwd=root)
    run = subprocess.Popen(command(killed), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=root)
    state = killed.with_name(killed.name + ".state")
    deadline = time.monotonic() + HANG_SECONDS
    while not state.exists() and run.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert run.poll() is None, "the run ended before it could be killed during epoch 2"
    time.sleep(0.5)  # into epoch 2 (an epoch of 8,000 8x8 maps takes about 1.5 s)
    run.send_signal(signal.SIGKILL)
    run.wait()
    assert not killed.exists()
    subprocess.run(command(killed, "--resume"), check=True, capture_output=True, timeout=HANG_SECONDS, cwd=root)
    a = torch.load(whole, weights_only=True)["state_dict"]
    b = torch.load(killed, weights_only=True)["state_dict"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
