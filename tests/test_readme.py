"""The README's quick-start code runs as written (with fewer training steps and episodes)."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_quick_start_blocks_run():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    assert len(blocks) >= 2 and "ObstacleAttackWrapper" in blocks[0] and "VectorObstacleAttack" in blocks[1]
    code = "\n".join(blocks[:2])
    shorter = {"learn(2_048)": "learn(128)", "n_eval_episodes=200": "n_eval_episodes=8",
               "n_eval_episodes=20)": "n_eval_episodes=4)"}
    for old, new in shorter.items():
        assert old in code, old  # the README still says what this test shortens
        code = code.replace(old, new)
    namespace: dict = {}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no SB3 warning (a missing Monitor, say) in code we tell users to copy
        exec(compile(code, str(README), "exec"), namespace)
    assert len(namespace["info"]["attack"]["cells"]) == 2
