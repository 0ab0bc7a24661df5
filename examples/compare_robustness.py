"""Compare two agents under the paper's attack and its random baseline, on a handful of held-out maps.

By default the VIN shipped for 8x8 against a PPO agent: ``--ppo PATH`` (or the
shipped ``agents/checkpoints/ppo_8x8.zip``) if there is one, otherwise a small
PPO trained here first (``--train-steps``, 30,000 by default: about half a
minute on one core; ``--quick`` trains 1,024 steps and attacks 8 maps, a
smoke test). It runs :func:`gridnav.studies.robustness.run_robustness` with small
settings and prints its table; the files go to ``--out``. Works from a
checkout without installing the package:

    python examples/compare_robustness.py
    python examples/compare_robustness.py --quick --out /tmp/compare
    python examples/compare_robustness.py --agents vin,dqn --dqn runs/dqn_8x8.zip

The full study is ``gridnav robustness`` (see the README).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents.baselines import DQNConfig, PPOConfig, shipped_path  # noqa: E402
from gridnav.studies.robustness import RobustnessConfig, run_robustness  # noqa: E402
from gridnav.studies.training import train_baseline  # noqa: E402
from gridnav_env.generation import SUPPORTED_SIZES  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", default="vin,ppo", help="two (or more) of vin, ppo, dqn")
    parser.add_argument("--size", type=int, default=8, choices=SUPPORTED_SIZES)
    parser.add_argument("--maps", type=int, default=50)
    parser.add_argument("--n", type=int, nargs="+", default=[1, 3])
    parser.add_argument("--vin", default=None, help="a VIN checkpoint (default: the shipped one)")
    parser.add_argument("--ppo", default=None, help="a PPO model .zip")
    parser.add_argument("--dqn", default=None, help="a DQN model .zip")
    parser.add_argument("--train-steps", type=int, default=30_000,
                        help="steps of a baseline trained here if none is given")
    parser.add_argument("--quick", action="store_true", help="1,024 training steps and 8 maps: a smoke test")
    parser.add_argument("--out", default="results/compare_robustness")
    args = parser.parse_args(argv)

    agents = tuple(a for a in args.agents.split(",") if a)
    steps = 1_024 if args.quick else args.train_steps
    paths = {"vin": args.vin, "ppo": args.ppo, "dqn": args.dqn}
    scratch = Path(tempfile.mkdtemp(prefix="compare_robustness_"))
    for kind, config_cls in (("ppo", PPOConfig), ("dqn", DQNConfig)):
        if kind in agents and paths[kind] is None and not shipped_path(kind, args.size).is_file():
            out = scratch / f"{kind}_{args.size}x{args.size}.zip"
            extra = {"learning_starts": min(1_000, steps // 2)} if kind == "dqn" else {}
            print(f"no {kind.upper()} model given or shipped: training one for {steps} steps ({out})")
            config = config_cls(size=args.size, total_timesteps=steps, eval_freq=steps, out=str(out), **extra)
            train_baseline(config, eval_maps=20, log=None)
            paths[kind] = str(out)

    config = RobustnessConfig(
        agents=agents, n_values=tuple(args.n), size=args.size, maps=8 if args.quick else args.maps,
        out_dir=args.out, **paths,
    )
    run_robustness(config)
    return 0


if __name__ == "__main__":
    sys.exit(main())
