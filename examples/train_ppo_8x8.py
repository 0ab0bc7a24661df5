"""Train a small PPO agent on GridNav-8x8 with GridNavCNN features and print its held-out success.

The default run (60,000 env steps) takes under a minute on one free laptop
CPU core (1,400 env steps/s measured; 145 s on a busy 2-core machine) and
reached 94% deterministic success on 200 held-out maps in that measured run
(seed 0); ``--quick`` (2,048 steps) only checks that everything runs. Works from a
checkout without installing the package:

    python examples/train_ppo_8x8.py
    python examples/train_ppo_8x8.py --quick --out /tmp/ppo_8x8.zip

The model, its metadata (``.json``) and learning curve (``.curve.csv``) are
written to ``--out``; ``gridnav robustness --size 8 --ppo OUT`` attacks it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents.baselines import PPOConfig, evaluate_baseline, train_ppo  # noqa: E402
from gridnav.studies.protocol import MapProtocol  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=60_000)
    parser.add_argument("--quick", action="store_true", help="2,048 steps and 20 evaluation maps: a smoke test")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="runs/ppo_8x8_example.zip")
    args = parser.parse_args(argv)

    config = PPOConfig(
        size=8,
        total_timesteps=2_048 if args.quick else args.timesteps,
        eval_freq=1_024 if args.quick else 25_000,
        seed=args.seed,
        out=args.out,
    )
    # Held-out maps of the attack experiment: never seen in training, the maps `gridnav robustness` attacks.
    eval_maps = MapProtocol(size=8).held_out_maps(20 if args.quick else 200)
    model = train_ppo(config, eval_maps)
    result = evaluate_baseline(model, eval_maps)
    print(f"PPO after {model.num_timesteps} steps: {100 * result['success']:.1f}% success on "
          f"{result['maps']} held-out 8x8 maps, {result['extra_steps']:.2f} extra steps on the solved ones")
    return 0


if __name__ == "__main__":
    sys.exit(main())
