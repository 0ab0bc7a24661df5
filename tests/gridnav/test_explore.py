"""``gridnav explore``: the JSON endpoints of a real server on an ephemeral port, its refusals, and the page in a
real headless Chromium (skipped, with the reason, where chromium or playwright is missing)."""

from __future__ import annotations

import http.client
import io
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from agents import VINPolicy
from attacks.evaluation import clean_runs, rollout_outcomes
from attacks.search import greedy_search, oracle_labels
from gridnav.cli import main
from gridnav.explore import Explorer, make_server
from gridnav_env.datasets import MapDataset, generate_maps, vin_author_test_set
from gridnav_env.grid import GridMap

#: An authors' 28x28 test map whose victim one obstacle fools (found with the oracle; the test finds the cell).
FOOLED_MAP = 15

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"


@pytest.fixture(scope="module")
def server():
    explorer = Explorer(28, "vin")
    srv = make_server(explorer, "127.0.0.1", 0)
    thread = threading.Thread(target=srv.serve_forever, daemon=True)
    thread.start()
    yield srv
    srv.shutdown()
    srv.server_close()


def request(srv, method: str, path: str, body=None, headers: dict | None = None):
    """(status, headers, parsed JSON or bytes) of one request to ``srv``."""
    host, port = srv.server_address[:2]
    conn = http.client.HTTPConnection(host, port, timeout=60)
    data = None if body is None else (body if isinstance(body, bytes) else json.dumps(body).encode())
    hdrs = {"Content-Type": "application/json"} if body is not None else {}
    hdrs.update(headers or {})
    conn.request(method, path, body=data, headers=hdrs)
    resp = conn.getresponse()
    raw = resp.read()
    conn.close()
    if "json" in (resp.getheader("Content-Type") or ""):
        return resp.status, resp, json.loads(raw)
    return resp.status, resp, raw


@pytest.fixture(scope="module")
def fooling_cell():
    """The oracle's first cell that fools the shipped VIN under both criteria on map FOOLED_MAP."""
    policy = VINPolicy.pretrained(28)
    clean = clean_runs(policy, vin_author_test_set(28)[FOOLED_MAP:FOOLED_MAP + 1])
    lab = oracle_labels(policy, clean)
    cells = np.argwhere(lab["success_steps"][0] & lab["success_cost"][0] & (lab["step_increase"][0] < 999))
    assert len(cells), "the oracle finds no fooling cell on the chosen map"
    return tuple(int(v) for v in cells[0]), clean


def test_a_map_by_index_and_by_seed(server):
    status, _, m = request(server, "GET", "/api/map?source=authors&index=3")
    assert status == 200
    ref = vin_author_test_set(28)[3]
    assert np.array_equal(np.array(m["obstacles"], bool), ref.obstacles) and tuple(m["start"]) == ref.start
    assert m["base"] == m["obstacles"]
    status, _, g = request(server, "GET", "/api/map?source=generated&seed=7")
    assert status == 200 and np.array_equal(np.array(g["obstacles"], bool), generate_maps(1, 28, 7).obstacles[0])


def test_a_click_changes_the_map_exactly_there_and_the_path_is_the_vins(server, fooling_cell):
    (r, c), clean = fooling_cell
    _, _, m = request(server, "GET", f"/api/map?source=authors&index={FOOLED_MAP}")
    status, _, before = request(server, "POST", "/api/plan", {"map": m})
    assert status == 200 and before["added"] == [] and before["fooled"] == {"steps": False, "cost": False}
    assert before["victim"]["path"] == clean.paths[0].tolist()
    status, _, after = request(server, "POST", "/api/plan", {"map": m, "toggle": [r, c]})
    assert status == 200
    diff = np.argwhere(np.array(after["map"]["obstacles"]) != np.array(m["obstacles"]))
    assert diff.tolist() == [[r, c]] and after["map"]["obstacles"][r][c] == 1 and after["added"] == [[r, c]]
    grid_map = GridMap(np.array(after["map"]["obstacles"], bool), tuple(m["start"]), tuple(m["goal"]))
    assert after["victim"]["path"] == [list(cell) for cell in VINPolicy.pretrained(28).plan(grid_map)[0].path()]
    assert after["victim"]["path"] != before["victim"]["path"]
    # The verdict is attacks.evaluation.rollout_outcomes' on the same cell.
    expected = rollout_outcomes(VINPolicy.pretrained(28), clean, np.array([[[r, c]]]))
    assert after["fooled"] == {"steps": bool(expected["success_steps"][0]), "cost": bool(expected["success_cost"][0])}
    assert after["fooled"] == {"steps": True, "cost": True}
    # A second click there removes it again.
    status, _, back = request(server, "POST", "/api/plan", {"map": after["map"], "toggle": [r, c]})
    assert back["map"]["obstacles"] == m["obstacles"] and back["victim"]["path"] == before["victim"]["path"]


def test_a_click_is_well_under_100_ms(server):
    _, _, m = request(server, "GET", "/api/map?source=authors&index=0")
    request(server, "POST", "/api/plan", {"map": m})  # the reference run, kept
    free = np.argwhere(~np.array(m["obstacles"], bool))
    cells = [cell for cell in free.tolist() if cell not in (m["start"], m["goal"])][:10]
    times = []
    for cell in cells:
        t0 = time.perf_counter()
        status, _, _ = request(server, "POST", "/api/plan", {"map": m, "toggle": cell})
        times.append(time.perf_counter() - t0)
        assert status == 200
    assert np.median(times) < 0.1, times


def test_overlays(server, fooling_cell):
    (r, c), _ = fooling_cell
    _, _, m = request(server, "GET", f"/api/map?source=authors&index={FOOLED_MAP}")
    for kind in ("reward", "value", "scores", "detector"):
        status, _, o = request(server, "POST", "/api/overlay", {"map": m, "kind": kind, "k": 5})
        assert status == 200, o
        assert np.array(o["values"], dtype=float).shape == (28, 28)
        if kind in ("scores", "detector"):
            assert len(o["top"]) == 5
    status, _, o = request(server, "POST", "/api/overlay", {"map": m, "kind": "oracle"})
    assert status == 200 and [r, c] in o["steps"] and [r, c] in o["cost"]


def test_attacks_list_their_queries(server):
    _, _, m = request(server, "GET", "/api/map?source=authors&index=5")
    for strategy in ("paper", "learned"):
        status, _, a = request(server, "POST", "/api/attack", {"map": m, "strategy": strategy, "k": 5})
        assert status == 200, a
        assert len(a["queries"]) == 5 and all(len(q["cells"]) == 1 for q in a["queries"])
    status, _, a = request(server, "POST", "/api/attack", {"map": m, "strategy": "greedy", "n": 2})
    assert status == 200
    assert {q["round"] for q in a["queries"]} == {0, 1}
    ds = vin_author_test_set(28)[5:6]
    expected = greedy_search(VINPolicy.pretrained(28), clean_runs(VINPolicy.pretrained(28), ds), 2)
    assert sorted(a["queries"][a["best"]]["cells"]) == sorted(expected["cells"][0].tolist())
    assert a["queries"][a["best"]]["fooled"]["steps"] == bool(expected["success_steps"][0])


def test_the_map_downloads_as_a_dataset(server, tmp_path):
    _, _, m = request(server, "GET", "/api/map?source=authors&index=2")
    status, resp, raw = request(server, "POST", "/api/npz", {"map": m})
    assert status == 200 and "attachment" in resp.getheader("Content-Disposition")
    (tmp_path / "m.npz").write_bytes(raw)
    assert MapDataset.load(tmp_path / "m.npz")[0] == vin_author_test_set(28)[2]


@pytest.mark.parametrize("body, message", [
    ({"map": {"obstacles": [[0]], "start": [1, 1], "goal": [2, 2]}}, "must be 28 rows of 28"),
    ({"nomap": 1}, '"map" must be an object'),
    ("not an object", "JSON object"),
])
def test_bad_maps_get_clear_messages(server, body, message):
    status, _, out = request(server, "POST", "/api/plan", body)
    assert status == 400 and message in out["error"]


def test_errors_are_clear(server):
    _, _, m = request(server, "GET", "/api/map?source=authors&index=1")
    status, _, out = request(server, "POST", "/api/plan", {"map": m, "toggle": m["start"]})
    assert status == 400 and "is the start" in out["error"]
    status, _, out = request(server, "POST", "/api/plan", {"map": m, "toggle": [0, 3]})
    assert status == 400 and "outside the map's interior" in out["error"]
    status, _, out = request(server, "POST", "/api/plan", b"{not json", {"Content-Type": "application/json"})
    assert status == 400 and "not JSON" in out["error"]
    status, _, out = request(server, "GET", "/api/map?source=authors&index=99999")
    assert status == 400 and "index must be in 0..999" in out["error"]
    status, _, out = request(server, "GET", "/api/map?source=file&index=0")
    assert status == 400 and "--maps" in out["error"]
    status, _, out = request(server, "POST", "/api/overlay", {"map": m, "kind": "nope"})
    assert status == 400 and "kind must be one of" in out["error"]
    status, _, out = request(server, "POST", "/api/attack", {"map": m, "strategy": "greedy", "n": 99})
    assert status == 400 and "n must be an integer in 1..10" in out["error"]


def test_other_origins_are_refused(server):
    host, port = server.server_address[:2]
    _, _, m = request(server, "GET", "/api/map?source=authors&index=1")
    for headers in ({"Origin": "http://evil.example"}, {"Host": f"evil.example:{port}"},
                    {"Origin": f"http://{host}:{port + 1}"}, {"Sec-Fetch-Site": "cross-site"}):
        status, _, out = request(server, "POST", "/api/plan", {"map": m}, headers)
        assert status == 403 and "other origins" in out["error"], headers
        status, _, _ = request(server, "GET", "/", headers=headers)
        assert status == 403
    status, _, _ = request(server, "POST", "/api/plan", {"map": m}, {"Origin": f"http://{host}:{port}"})
    assert status == 200


@pytest.mark.parametrize("path", ["/static/../explore.py", "/static/..%2Fexplore.py", "/static/%2e%2e/cli.py",
                                  "/static//etc/passwd", "/../../etc/passwd", "/static/explore_static/index.html"])
def test_only_its_own_static_files_are_served(server, path):
    status, _, _ = request(server, "GET", path)
    assert status == 404
    status, resp, body = request(server, "GET", "/static/explore.js")
    assert status == 200 and resp.getheader("Content-Type").startswith("text/javascript") and b"canvas" in body


def test_the_command_line_refuses_in_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.npz"
    generate_maps(2, 16, 0).save(bad)
    assert main(["explore", "--maps", str(bad)]) == 2
    assert capsys.readouterr().err.strip() == f"gridnav: error: --maps {str(bad)!r} holds 16x16 maps, not --size 28"
    assert main(["explore", "--victim", "nope"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("gridnav: error: victim 'nope' is not a known name") and "\n" not in err
    srv = make_server(Explorer(28), "127.0.0.1", 0)
    try:
        assert main(["explore", "--port", str(srv.server_address[1])]) == 2
        err = capsys.readouterr().err.strip()
        assert err == f"gridnav: error: port {srv.server_address[1]} on 127.0.0.1 is in use; pick another with --port"
    finally:
        srv.server_close()


def test_explore_help_imports_no_torch():
    probe = ("import contextlib, io, sys\nfrom gridnav.cli import main\nout = io.StringIO()\n"
             "with contextlib.redirect_stdout(out):\n    try:\n        main(['explore', '--help'])\n"
             "    except SystemExit as exc:\n        code = exc.code\n"
             "print(code, len(out.getvalue()), 'torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=True)
    code, length, torch_loaded = out.stdout.split()
    assert (code, torch_loaded) == ("0", "False") and int(length) > 200


# -- the page in a real browser ---------------------------------------------------------------------------
def _browser_missing() -> str | None:
    if not os.path.exists(CHROMIUM):
        return "no chromium at /usr/bin/chromium (apt-get install -y chromium)"
    try:
        import playwright.sync_api  # noqa: F401  (optional: the dev extra's browser client)
    except ImportError:
        return "the playwright client is not installed (pip install playwright; never `playwright install`)"
    return None


def _pixel(png: bytes, x: float, y: float) -> np.ndarray:
    from PIL import Image  # noqa: PLC0415  (matplotlib's dependency, only this test reads PNGs)

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))[int(y), int(x)].astype(int)


@pytest.mark.skipif(_browser_missing() is not None, reason=str(_browser_missing()))
def test_the_page_shows_the_path_change_and_the_fooled_badge(server, fooling_cell, tmp_path):
    from playwright.sync_api import sync_playwright  # noqa: PLC0415

    (r, c), clean = fooling_cell
    old_path = {tuple(cell) for cell in clean.paths[0].tolist()}
    args = ["--no-sandbox", "--headless", "--disable-gpu", "--disable-background-networking",
            "--disable-component-update", "--disable-sync", "--no-first-run"]
    with tempfile.TemporaryDirectory() as profile, sync_playwright() as pw:
        browser = pw.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, headless=True, args=args,
                                                        viewport={"width": 1200, "height": 900},
                                                        device_scale_factor=1)
        try:
            page = browser.pages[0] if browser.pages else browser.new_page()
            errors: list[str] = []
            page.on("pageerror", lambda exc: errors.append(str(exc)))
            page.goto(f"{server.url}?source=authors&index={FOOLED_MAP}")
            page.locator("body[data-plans='1']").wait_for(state="attached", timeout=30_000)
            assert page.text_content("#fooled-steps") == "no obstacle added"
            box = page.locator("#grid").bounding_box()
            size = box["width"] / 28
            page.mouse.click(box["x"] + (c + 0.5) * size, box["y"] + (r + 0.5) * size)
            page.locator("body[data-plans='2']").wait_for(state="attached", timeout=30_000)
            assert page.text_content("#fooled-steps") == "fooled"
            assert page.text_content("#fooled-cost") == "fooled"
            shot = page.locator("#grid").screenshot(path=str(tmp_path / "explore.png"))
            assert not errors, errors
        finally:
            browser.close()
    _, _, m = request(server, "GET", f"/api/map?source=authors&index={FOOLED_MAP}")
    new_path = request(server, "POST", "/api/plan", {"map": m, "toggle": [r, c]})[2]["victim"]["path"]
    fresh = [tuple(cell) for cell in new_path[1:-1] if tuple(cell) not in old_path]
    assert fresh, "the attacked path should leave the clean one"
    scale = box["width"] / (28 * size)
    for rr, cc in fresh[:3]:  # the victim's new path is drawn in blue (#1565c0) through the cell centres
        rgb = _pixel(shot, (cc + 0.5) * size * scale, (rr + 0.5) * size * scale)
        assert np.abs(rgb - [0x15, 0x65, 0xC0]).max() < 40, (rr, cc, rgb)
    assert np.abs(_pixel(shot, (c + 0.5) * size, (r + 0.5) * size) - [0xEF, 0x6C, 0x00]).max() < 40  # the obstacle
    assert Path(tmp_path / "explore.png").stat().st_size > 1000
