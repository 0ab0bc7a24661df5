"""The code of README.md and of the docs pages runs as written, each block alone in a fresh interpreter.

The rule: a fence that reads exactly ```python opens a runnable block. Each such block must run by itself (its own
imports, nothing from the blocks before it) with ``python`` from the repository root. Code that is only there to be
read is either written as ```{code-block} python (a docs page) or has the line ``<!-- not run -->`` right above its
fence; any other info string (```bash, a bare ```) is never run.

Blocks run with fewer training steps and episodes than they show (``SHORTER``; each text it replaces must still be in
its page, so this test notices when the page changes) and with every warning an error: no SB3 warning (a missing
Monitor, say) in code we tell users to copy.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = [README, *sorted(p for p in (ROOT / "docs").rglob("*.md") if "_build" not in p.parts)]

#: Text of a page's blocks -> what the test runs instead (smaller, same code paths).
SHORTER = {
    "README.md": {
        'n_envs=2)).learn(2_048)': "n_envs=2), n_steps=64, n_epochs=1).learn(128)",  # one short rollout, one epoch
        "n_eval_episodes=200": "n_eval_episodes=8",
        "n_eval_episodes=20)": "n_eval_episodes=4)",
    },
}
#: A line of a block -> a check run after that block (the block must still hold the line).
CHECKS = {
    'print(info["attack"]["cells"])': 'assert len(info["attack"]["cells"]) == 2, info["attack"]',
}
FENCE = re.compile(r"^(?P<above>[^\n]*)\n```python\n(?P<code>.*?)^```", re.S | re.M)
NOT_RUN = "<!-- not run -->"
TIMEOUT_S = 600


def runnable_blocks(page: Path) -> list[str]:
    """The runnable blocks of ``page`` (see the module docstring), in order."""
    return [m["code"] for m in FENCE.finditer("\n" + page.read_text()) if m["above"].strip() != NOT_RUN]


def name(page: Path) -> str:
    return page.relative_to(ROOT).as_posix()


BLOCKS = [(page, i, code) for page in PAGES for i, code in enumerate(runnable_blocks(page))]


def test_readme_quick_start_is_there():
    blocks = runnable_blocks(README)
    assert len(blocks) >= 2 and "ObstacleAttackWrapper" in blocks[0] and "VectorObstacleAttack" in blocks[1]
    for line in CHECKS:  # each check still has its block
        assert any(line in code for _, _, code in BLOCKS), f"no block holds {line!r} any more: update CHECKS"


@pytest.mark.parametrize("page", list(SHORTER), ids=str)
def test_shortened_text_still_there(page):
    code = "\n".join(runnable_blocks(ROOT / page))
    for old in SHORTER[page]:
        assert old in code, f"{page} no longer says {old!r}: update SHORTER"


@pytest.mark.parametrize(("page", "index", "code"), BLOCKS, ids=[f"{name(p)}:{i}" for p, i, _ in BLOCKS])
def test_block_runs_alone(page, index, code):
    for old, new in SHORTER.get(name(page), {}).items():
        code = code.replace(old, new)
    checks = [check for line, check in CHECKS.items() if line in code]
    program = code + "".join(f"\n{check}\n" for check in checks)
    result = subprocess.run(
        [sys.executable, "-W", "error", "-c", program], cwd=ROOT, capture_output=True, text=True,
        timeout=TIMEOUT_S,
    )
    assert result.returncode == 0, f"{name(page)}, python block {index}:\n{result.stdout}\n{result.stderr}"
