"""``gridnav explore``: the JSON endpoints of a real server on an ephemeral port, its refusals, and the page in a
real headless Chromium (skipped, with the reason, where chromium or playwright is missing)."""

from __future__ import annotations

import http.client
import io
import json
import os
import re
import shutil
import socket
import struct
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
from gridnav.explore import model as explore
from gridnav.explore import server as explore_server
from gridnav_env.datasets import MapDataset, generate_maps, vin_author_test_set
from gridnav_env.grid import GridMap
from gridnav_env.rendering import PALETTE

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
    assert status == 400 and "not valid JSON" in out["error"]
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


BROWSER_ARGS = ["--no-sandbox", "--headless", "--disable-gpu", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--no-first-run"]

needs_browser = pytest.mark.skipif(_browser_missing() is not None, reason=str(_browser_missing()))


@pytest.fixture(scope="module")
def chromium():
    """One headless Chromium (a persistent context in a throw-away profile) for the module's page tests."""
    from playwright.sync_api import sync_playwright  # noqa: PLC0415

    with tempfile.TemporaryDirectory() as profile, sync_playwright() as pw:
        context = pw.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, headless=True,
                                                        args=BROWSER_ARGS, viewport={"width": 1200, "height": 900},
                                                        device_scale_factor=1)
        try:
            yield context
        finally:
            context.close()


def serve_explorer(explorer: Explorer):
    srv = make_server(explorer, "127.0.0.1", 0)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    return srv


def stop(srv) -> None:
    srv.shutdown()
    srv.server_close()


class Page:
    """A page of the explorer in ``chromium``, its script's errors collected."""

    def __init__(self, chromium, srv, query: str = "") -> None:
        self.page = chromium.new_page()
        self.errors: list[str] = []
        self.page.on("pageerror", lambda exc: self.errors.append(str(exc)))
        self.page.goto(f"{srv.url}{query}")
        self.size = srv.explorer.size
        self.settled()

    def settled(self, timeout: float = 60_000) -> None:
        """Wait until nothing is asked of the server and the plan shown is the map's."""
        self.wait("document.body.dataset.state === 'ready' && state.plan !== null && "
                  "state.planVersion === state.version", timeout)

    def wait(self, expression: str, timeout: float = 30_000) -> None:
        """Wait until ``expression`` is true in the page (polled here: the page's CSP forbids the eval that
        playwright's ``wait_for_function`` needs)."""
        deadline = time.monotonic() + timeout / 1000
        while not self.page.evaluate(expression):
            assert time.monotonic() < deadline, f"timed out waiting for {expression}"
            time.sleep(0.01)

    def js(self, expression: str):
        return self.page.evaluate(expression)

    def text(self, selector: str) -> str:
        return self.page.text_content(selector)

    def centre(self, r: int, c: int) -> tuple[float, float]:
        box = self.page.locator("#grid").bounding_box()
        s = box["width"] / self.size
        return box["x"] + (c + 0.5) * s, box["y"] + (r + 0.5) * s

    def click_cell(self, r: int, c: int) -> None:
        self.page.mouse.click(*self.centre(r, c))

    def shot(self) -> tuple[np.ndarray, float]:
        """The canvas as RGB pixels, and the pixels per cell."""
        from PIL import Image  # noqa: PLC0415

        png = self.page.locator("#grid").screenshot()
        rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
        return rgb, rgb.shape[1] / self.size

    def close(self) -> None:
        assert not self.errors, self.errors
        self.page.close()


def _rgb(role: str) -> np.ndarray:
    return np.array(PALETTE[role])


def _near(rgb: np.ndarray, role: str, tol: int = 30) -> bool:
    return bool(np.abs(rgb - _rgb(role)).max() < tol)


def _cell_pixel(img: np.ndarray, s: float, r: int, c: int, dy: float = 0.5, dx: float = 0.5) -> np.ndarray:
    return img[int((r + dy) * s), int((c + dx) * s)]


@pytest.fixture(scope="module")
def slow_small():
    """The shipped 8x8 VIN slowed down to 0.3 s a victim call (a server that answers later than clicks come), and a
    map; :data:`explore.JOB_CHUNK` is 2 cells while it serves."""

    class Slow:
        def __init__(self, planner, delay: float) -> None:
            self.planner, self.delay = planner, delay

        def plan_arrays(self, maps, max_steps=None):
            time.sleep(self.delay)
            return self.planner.plan_arrays(maps, max_steps)

    explorer = Explorer(8, "vin")
    explorer.policy = Slow(explorer.policy, 0.3)
    srv = serve_explorer(explorer)
    chunk, explore.JOB_CHUNK = explore.JOB_CHUNK, 2
    try:
        yield srv, explorer
    finally:
        explore.JOB_CHUNK = chunk
        stop(srv)


@pytest.fixture(scope="module")
def small_server():
    srv = serve_explorer(Explorer(8, "vin"))
    yield srv
    stop(srv)


@needs_browser
def test_the_page_shows_the_path_change_and_the_fooled_badge(server, fooling_cell, chromium, tmp_path):
    (r, c), clean = fooling_cell
    old_path = {tuple(cell) for cell in clean.paths[0].tolist()}
    page = Page(chromium, server, f"?source=authors&index={FOOLED_MAP}")
    assert page.text("#fooled-steps") == "no obstacle added"
    page.click_cell(r, c)
    page.settled()
    assert page.text("#fooled-steps") == "fooled" and page.text("#fooled-cost") == "fooled"
    shot = page.page.locator("#grid").screenshot(path=str(tmp_path / "explore.png"))
    if os.environ.get("GRIDNAV_EXPLORE_FIGURE"):  # the docs' figure: docs/figures/explore.png
        shutil.copyfile(tmp_path / "explore.png", os.environ["GRIDNAV_EXPLORE_FIGURE"])
    new_path = page.js("state.plan.victim.path")
    img, s = page.shot()
    page.close()
    fresh = [tuple(cell) for cell in new_path[1:-1] if tuple(cell) not in old_path]
    assert fresh, "the attacked path should leave the clean one"
    for rr, cc in fresh[:3]:  # the victim's new path is drawn in the palette's attacked_path through the centres
        assert _near(_cell_pixel(img, s, rr, cc), "attacked_path"), (rr, cc)
    assert _near(_cell_pixel(img, s, r, c, 0.2, 0.2), "added")  # the obstacle (a corner: the path may cross it)
    assert Path(tmp_path / "explore.png").stat().st_size > 1000 and len(shot) > 1000


@needs_browser
def test_colours_are_the_palettes_and_the_path_before_is_drawn_over_the_shortest(small_server, chromium):
    explorer = small_server.explorer
    found = None  # a map and an added obstacle after which the path before the edit runs along the shortest path
    for index in range(60):
        m = explorer.map("authors", index)
        before = explorer.plan({"map": m})
        clean = {tuple(x) for x in before["victim"]["path"][1:-1]}
        for cell in before["victim"]["path"][1:-1]:
            after = explorer.plan({"map": m, "toggle": cell})
            shared = [x for x in (after["shortest"] or {"path": []})["path"][1:-1] if tuple(x) in clean and x != cell]
            if shared:
                found = index, cell, shared[0]
                break
        if found:
            break
    assert found, "no 8x8 map where the clean path and the shortest path after an edit share a cell"
    index, (r, c), (sr, sc) = found
    page = Page(chromium, small_server, f"?index={index}")
    page.click_cell(r, c)
    page.settled()
    img, s = page.shot()
    m = page.js("state.map")
    page.close()
    assert _near(_cell_pixel(img, s, *m["start"]), "start") and _near(_cell_pixel(img, s, *m["goal"]), "goal")
    assert _near(_cell_pixel(img, s, r, c, 0.15, 0.15), "added")
    y0, x0 = int((sr + 0.5) * s), int((sc + 0.5) * s)
    around = img[y0 - int(s * 0.3): y0 + int(s * 0.3), x0 - int(s * 0.3): x0 + int(s * 0.3)].reshape(-1, 3)
    on = np.abs(around - _rgb("clean_path")).max(axis=1) < 30
    assert on.mean() > 0.03, f"the dashed path before the edit is not visible at {(sr, sc)} on the shortest path"
    assert (np.abs(around - _rgb("shortest_path")).max(axis=1) < 30).mean() > 0.1  # and the shortest path is there


@needs_browser
def test_the_page_opens_on_a_map_every_shipped_victim_solves(server, chromium):
    page = Page(chromium, server)
    assert page.js("document.getElementById('number').value") == str(explore.DEFAULT_MAPS[28])
    assert page.text("#fooled-steps") == "no obstacle added"
    assert page.js("state.plan.shortest.steps") >= explore.DEFAULT_MIN_MOVES[28]
    page.close()


@pytest.mark.parametrize("size", [8, 16, 28])
def test_the_default_maps_are_the_first_every_shipped_victim_solves(size):
    index = explore.DEFAULT_MAPS[size]
    assert explore.default_map_index(size) == index
    ds = vin_author_test_set(size)[index:index + 1]
    for victim in explore.SHIPPED_VICTIMS:
        from agents.victims import load_victim  # noqa: PLC0415

        assert clean_runs(load_victim(victim, size), ds).reached[0], victim


@pytest.fixture(scope="module")
def failing():
    """The shipped 8x8 PPO, which fails the authors' 8x8 map 0 without any edit."""
    explorer = Explorer(8, "ppo")
    assert not explorer.plan({"map": explorer.map("authors", 0)})["clean"]["reached"]
    srv = serve_explorer(explorer)
    yield srv
    stop(srv)


def test_a_map_the_victim_fails_clean_fools_nothing_and_is_refused(failing):
    _, _, m = request(failing, "GET", "/api/map?source=authors&index=0")
    status, _, plan = request(failing, "POST", "/api/plan", {"map": m})
    assert status == 200 and plan["fails_clean"] and plan["fooled"] == {"steps": False, "cost": False}
    free = [cell for cell in np.argwhere(~np.array(m["obstacles"], bool)).tolist()
            if cell not in (m["start"], m["goal"])]
    for cell in free[:6]:
        status, _, after = request(failing, "POST", "/api/plan", {"map": m, "toggle": cell})
        assert status == 200 and after["fails_clean"] and after["fooled"] == {"steps": False, "cost": False}
    for path, body in (("/api/overlay", {"kind": "oracle"}), ("/api/attack", {"strategy": "greedy"}),
                       ("/api/attack", {"strategy": "paper"})):
        status, _, out = request(failing, "POST", path, {"map": m, **body})
        assert status == 422 and "fails this map without edits" in out["error"] and "\n" not in out["error"]


@needs_browser
def test_the_page_says_fails_without_edits_and_refuses_the_oracle(failing, chromium):
    page = Page(chromium, failing, "?index=0")
    assert page.text("#fooled-steps") == "fails without edits" == page.text("#fooled-cost")
    assert page.page.is_visible("#fails-note") and "fails this map without edits" in page.text("#fails-note")
    m = page.js("state.map")
    cell = next(cell for cell in np.argwhere(~np.array(m["obstacles"], bool)).tolist()
                if cell not in (m["start"], m["goal"]))
    page.click_cell(*cell)
    page.settled()
    assert page.js("state.plan.added") == [cell]
    assert page.text("#fooled-steps") == "fails without edits" == page.text("#fooled-cost")
    page.page.click("#compute-oracle")
    page.settled()
    assert "the oracle needs a map the victim solves" in page.text("#error")
    page.page.click("#run-attack")
    page.settled()
    assert "an attack needs a map the victim solves" in page.text("#error")
    assert page.page.is_hidden("#queries")
    page.close()


@needs_browser
def test_clicks_faster_than_answers_keep_every_obstacle_and_the_page_shows_it_is_busy(slow_small, chromium):
    srv, explorer = slow_small
    page = Page(chromium, srv, f"?index={explore.DEFAULT_MAPS[8]}")
    m = page.js("state.map")
    cells = [cell for cell in np.argwhere(~np.array(m["obstacles"], bool)).tolist()
             if cell not in (m["start"], m["goal"])][:3]
    calls = []
    original = explorer.plan
    explorer.plan = lambda payload: calls.append(1) or original(payload)
    try:
        for cell in cells:
            page.click_cell(*cell)
            time.sleep(0.1)  # a click every 0.1 s, each answer 0.3 s or more
        assert page.page.is_visible("#busy") and "computing" in page.text("#busy")
        assert page.js("document.body.dataset.state") == "busy"
        page.settled()
    finally:
        explorer.plan = original
    assert sorted(page.js("state.plan.added")) == sorted(cells)
    assert all(page.js("state.map.obstacles")[r][c] == 1 for r, c in cells)
    assert len(calls) <= 3  # one request at a time: the clicks made meanwhile went together
    assert page.page.is_hidden("#busy")
    page.close()


@needs_browser
def test_a_long_job_can_be_cancelled_and_its_worker_is_freed(slow_small, chromium):
    srv, explorer = slow_small
    page = Page(chromium, srv, f"?index={explore.DEFAULT_MAPS[8]}")
    cancelled = explorer.jobs_cancelled
    page.page.click("#compute-oracle")  # 0.3 s per 2 cells: seconds
    page.page.locator("#cancel").wait_for(state="visible", timeout=10_000)
    assert "the oracle" in page.text("#busy")
    time.sleep(0.4)
    t0 = time.perf_counter()
    page.page.click("#cancel")
    page.wait("document.body.dataset.state === 'ready'", 5_000)
    assert explorer._lock.acquire(timeout=2)  # the worker stopped at its next chunk
    explorer._lock.release()
    assert time.perf_counter() - t0 < 2 and explorer.jobs_cancelled == cancelled + 1
    assert "cancelled" in page.text("#overlay-note") and page.page.is_hidden("#cancel")
    page.click_cell(*next(cell for cell in np.argwhere(~np.array(page.js("state.map.obstacles"), bool)).tolist()
                          if cell not in (page.js("state.map.start"), page.js("state.map.goal"))))
    page.settled()  # the server answers the next request
    assert len(page.js("state.plan.added")) == 1
    page.close()


@needs_browser
def test_the_badges_follow_the_query_shown_and_go_to_the_answer(small_server, chromium):
    index = explore.DEFAULT_MAPS[8]
    page = Page(chromium, small_server, f"?index={index}")
    page.page.select_option("#attack", "greedy")
    page.page.fill("#attack-n", "2")
    page.page.click("#run-attack")
    page.page.locator("#queries").wait_for(state="visible", timeout=30_000)
    page.settled()
    attack = page.js("state.attack")
    assert len(attack["queries"]) > 2 and attack["best"] > 0
    word = {True: "fooled", False: "not fooled"}
    for i in range(3):
        q = attack["queries"][i]
        assert page.js("state.queryIndex") == i and f"query {i + 1}/" in page.text("#query-label")
        assert page.text("#fooled-steps") == word[q["fooled"]["steps"]]
        assert page.text("#fooled-cost") == word[q["fooled"]["cost"]]
        assert "query" in page.text("#verdict-of")
        page.page.click("#next")
    page.page.click("#goto-best")
    best = attack["queries"][attack["best"]]
    assert page.js("state.queryIndex") == attack["best"] and "(the attack's answer)" in page.text("#query-label")
    assert page.text("#fooled-steps") == word[best["fooled"]["steps"]]
    page.page.click("#close-attack")
    assert page.text("#fooled-steps") == "no obstacle added" and "as edited" in page.text("#verdict-of")
    page.close()


@needs_browser
def test_every_heat_overlay_has_a_colour_scale(small_server, chromium):
    page = Page(chromium, small_server, f"?index={explore.DEFAULT_MAPS[8]}")
    for kind in ("reward", "value", "scores", "detector"):
        page.page.select_option("#overlay", kind)
        page.wait(f"state.overlay && state.overlay.kind === '{kind}'", 30_000)
        page.settled()
        values = np.array(page.js("state.overlay.values"), dtype=float)
        assert page.page.is_visible("#scale") and page.page.is_visible("#scale-bar")
        lo, hi = np.nanmin(values), np.nanmax(values)
        assert float(page.text("#scale-min")) == pytest.approx(lo, rel=1e-2, abs=1e-3), kind
        assert float(page.text("#scale-max")) == pytest.approx(hi, rel=1e-2, abs=1e-3), kind
        bar = page.page.locator("#scale-bar").screenshot()
        from PIL import Image  # noqa: PLC0415

        px = np.asarray(Image.open(io.BytesIO(bar)).convert("RGB")).astype(int)
        assert np.abs(px[px.shape[0] // 2, 3] - px[px.shape[0] // 2, -4]).max() > 100  # low and high differ
    page.page.click("#compute-oracle")
    page.wait("state.overlay && state.overlay.kind === 'oracle'", 30_000)
    page.settled()
    assert page.page.is_hidden("#scale") and page.page.is_visible("#oracle-legend")
    page.page.select_option("#overlay", "")
    assert page.page.is_hidden("#scale") and page.page.is_hidden("#oracle-legend")
    page.close()


@needs_browser
def test_reset_restores_the_start_and_the_goal_too(small_server, chromium):
    page = Page(chromium, small_server, f"?index={explore.DEFAULT_MAPS[8]}")
    picked = page.js("state.picked")
    free = [cell for cell in np.argwhere(~np.array(picked["obstacles"], bool)).tolist()
            if cell not in (picked["start"], picked["goal"])]
    page.page.check("input[name=mode][value=start]")
    page.click_cell(*free[0])
    page.settled()
    page.page.check("input[name=mode][value=goal]")
    page.click_cell(*free[1])
    page.settled()
    page.page.check("input[name=mode][value=toggle]")
    page.click_cell(*free[2])
    page.settled()
    assert page.js("state.plan.map.start") == free[0] and page.js("state.plan.map.goal") == free[1]
    page.page.click("#reset")
    page.settled()
    now = page.js("state.plan.map")
    assert now["start"] == picked["start"] and now["goal"] == picked["goal"]
    assert now["obstacles"] == picked["obstacles"] and page.text("#fooled-steps") == "no obstacle added"
    page.close()


@pytest.mark.skipif(not os.environ.get("GRIDNAV_EXPLORE_TIMING"), reason="a measurement: GRIDNAV_EXPLORE_TIMING=1")
@needs_browser
def test_click_to_repaint_time_at_28x28(chromium):
    """The time from a click on the canvas to the frame that shows the victim's new path, in the real browser, for
    each shipped victim at 28x28 (median of 5 clicks, after one warm-up click)."""
    medians = {}
    for victim in explore.SHIPPED_VICTIMS:
        srv = serve_explorer(Explorer(28, victim))
        try:
            page = Page(chromium, srv)
            m = page.js("state.map")
            path = {tuple(x) for x in page.js("state.plan.victim.path")}
            cells = [cell for cell in np.argwhere(~np.array(m["obstacles"], bool)).tolist()
                     if tuple(cell) not in path][:6]
            times = []
            for cell in cells:
                page.page.evaluate("delete document.body.dataset.repaintMs")
                page.click_cell(*cell)
                page.wait("document.body.dataset.repaintMs !== undefined", 30_000)
                times.append(float(page.js("document.body.dataset.repaintMs")))
                page.settled()
            page.close()
        finally:
            stop(srv)
        medians[victim] = float(np.median(times[1:]))
        print(f"\n{victim}: click to repaint {medians[victim]:.1f} ms (median of {len(times) - 1}: {times[1:]})")
    assert all(v < 2000 for v in medians.values()), medians


# -- a server no client can hold (issue #43) --------------------------------------------------------------


@pytest.fixture(scope="module")
def small():
    """The cheapest victim (the shipped 8x8 VIN) and one of its maps, for servers with short limits."""
    explorer = Explorer(8, "vin")
    return explorer, explorer.map("generated", 0)


@pytest.fixture
def serve(small):
    """``serve(**limits)``: a fresh server on an ephemeral port, stopped after the test."""
    started = []

    def start(**limits):
        srv = make_server(small[0], "127.0.0.1", 0, **limits)
        thread = threading.Thread(target=srv.serve_forever, daemon=True)
        thread.start()
        started.append((srv, thread))
        return srv

    yield start
    for srv, thread in started:
        srv.shutdown()
        srv.server_close()
        for t in (thread, *srv.threads):  # the workers stop once they are done: the next test counts threads
            t.join(5)


def head(srv, method: str, path: str, length: int | None = None, extra: str = "") -> bytes:
    """The request line and headers of a request to ``srv`` (a JSON body of ``length`` bytes announced)."""
    host, port = srv.server_address[:2]
    lines = [f"{method} {path} HTTP/1.1", f"Host: {host}:{port}", "Content-Type: application/json"]
    if length is not None:
        lines.append(f"Content-Length: {length}")
    return ("\r\n".join(lines) + "\r\n" + extra + "\r\n").encode()


def answer(sock: socket.socket) -> tuple[int, dict[str, str], bytes]:
    """(status, headers, body) of the whole answer on ``sock``, read until the server closes; well-formed or fail."""
    data = b""
    while chunk := sock.recv(65536):
        data += chunk
    sock.close()
    top, sep, body = data.partition(b"\r\n\r\n")
    lines = top.decode("latin-1").split("\r\n")
    assert sep and re.fullmatch(r"HTTP/1\.[01] \d{3} .+", lines[0]), data[:200]
    headers = {k.strip().lower(): v.strip() for k, _, v in (line.partition(":") for line in lines[1:])}
    assert int(headers["content-length"]) == len(body), (headers, len(body))
    return int(lines[0].split()[1]), headers, body


def exchange(srv, data: bytes, timeout: float = 10) -> tuple[int, dict[str, str], bytes]:
    sock = socket.create_connection(srv.server_address[:2], timeout=timeout)
    sock.sendall(data)
    return answer(sock)


def wait_until(condition, seconds: float = 10) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        assert time.monotonic() < deadline, "timed out waiting"
        time.sleep(0.01)


def test_a_deeply_nested_body_is_a_400_in_one_line(serve, capfd):
    srv = serve()
    deep = b"[" * 500_000 + b"]" * 500_000  # 1 MB, 500,000 deep
    status, _, body = exchange(srv, head(srv, "POST", "/api/plan", len(deep)) + deep)
    error = json.loads(body)["error"]
    assert status == 400 and "nested deeper than 64 levels" in error and "\n" not in error
    status, _, body = exchange(srv, head(srv, "POST", "/api/attack", 3) + b"\xff\xfe{")
    assert status == 400 and "not UTF-8" in json.loads(body)["error"]
    wait_until(lambda: srv.in_flight == 0)
    assert capfd.readouterr().err == ""


def test_a_body_too_large_is_refused_before_it_is_read(serve):
    srv = serve(request_timeout=5)
    t0 = time.perf_counter()
    status, _, body = exchange(srv, head(srv, "POST", "/api/plan", explore_server.MAX_BODY + 1))  # the body never comes
    assert status == 413 and "at most 1,048,576 bytes" in json.loads(body)["error"]
    assert time.perf_counter() - t0 < 2
    status, _, body = exchange(srv, head(srv, "POST", "/api/plan"))
    assert status == 411 and "Content-Length" in json.loads(body)["error"]
    status, _, body = exchange(srv, head(srv, "POST", "/api/plan", extra="Content-Length: " + "9" * 40 + "\r\n"))
    assert status == 413 and "its Content-Length is 9999" in json.loads(body)["error"]
    for bad in ("-5", "abc", "1e3", "0x10", "1_0", "\u0661"):  # (U+0661: an Arabic-Indic one)
        status, _, body = exchange(srv, head(srv, "POST", "/api/plan", extra=f"Content-Length: {bad}\r\n"))
        assert status == 400 and "Content-Length must be a number" in json.loads(body)["error"], bad


def test_clients_that_hang_up_leave_no_traceback(serve, small, capfd):
    explorer, m = small
    srv = serve(queued=100)
    body = json.dumps({"map": m}).encode()
    with explorer._lock:  # the answers wait until every client has gone
        for i in range(60):
            sock = socket.create_connection(srv.server_address[:2], timeout=5)
            if i % 2:  # closing resets the connection
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            sock.sendall(head(srv, "POST", "/api/plan", len(body)) + body if i % 3 else b"POST /api/pl")
            sock.close()
        wait_until(lambda: srv.in_flight >= 30)
    wait_until(lambda: srv.in_flight == 0 and srv.receiving == 0)
    assert exchange(srv, head(srv, "POST", "/api/plan", len(body)) + body)[0] == 200
    assert capfd.readouterr().err == ""


def test_stalled_clients_hold_no_thread_and_a_normal_request_is_answered(serve, small):
    _, m = small
    srv = serve(request_timeout=3)
    body = json.dumps({"map": m}).encode()
    assert exchange(srv, head(srv, "POST", "/api/plan", len(body)) + body)[0] == 200  # the threads are started
    assert len(srv.threads) == 1 + explore_server.WORKERS and all(t.is_alive() for t in srv.threads)
    serving = set(threading.enumerate())
    stalled = []
    for i in range(60):  # half announce a body and never send it, half stop inside the headers
        sock = socket.create_connection(srv.server_address[:2], timeout=10)
        sock.sendall(head(srv, "POST", "/api/plan", 1000) if i % 2 else b"POST /api/plan HTTP/1.1\r\nHost: 1")
        stalled.append(sock)
    wait_until(lambda: srv.receiving == 60)
    t0 = time.perf_counter()
    status, _, info = exchange(srv, head(srv, "GET", "/api/info"), timeout=2)
    assert status == 200 and json.loads(info)["size"] == 8
    status, _, plan = exchange(srv, head(srv, "POST", "/api/plan", len(body)) + body, timeout=2)
    elapsed = time.perf_counter() - t0
    assert status == 200 and json.loads(plan)["victim"]["reached"] is not None
    assert elapsed < 1.0 and srv.receiving == 60
    assert set(threading.enumerate()) <= serving  # not one thread more for 60 stalled clients
    print(f"\n60 stalled clients: the server holds {len(srv.threads) + 1} threads (serve_forever's, the I/O one, "
          f"{explore_server.WORKERS} workers; {threading.active_count()} in the process), a GET and a POST answered "
          f"in {1e3 * elapsed:.0f} ms meanwhile")
    t1 = time.perf_counter()
    for sock in stalled:  # each is answered 408 once its time is up, and closed
        status, _, out = answer(sock)
        assert status == 408 and "did not arrive whole within 3 s" in json.loads(out)["error"]
    assert 2 < time.perf_counter() - t0 and time.perf_counter() - t1 < 5 and srv.receiving == 0


def test_clients_that_never_read_their_answer_hold_no_worker(serve, small):
    _, m = small
    srv = serve(request_timeout=2, workers=1)
    accept = srv.get_request

    def small_buffers():  # so that the page's script (16 KB) cannot all wait in the kernel's buffers
        sock, address = accept()
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4096)
        return sock, address

    srv.get_request = small_buffers
    idle = []
    for _ in range(20):
        sock = socket.socket()
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        sock.connect(srv.server_address[:2])
        sock.sendall(head(srv, "GET", "/static/explore.js"))  # and never read
        idle.append(sock)
    wait_until(lambda: srv.sending >= 10 and srv.in_flight == 0)  # (the kernel takes a few whole)
    body = json.dumps({"map": m}).encode()
    t0 = time.perf_counter()
    assert exchange(srv, head(srv, "POST", "/api/plan", len(body)) + body, timeout=2)[0] == 200
    assert time.perf_counter() - t0 < 1 and len(srv.threads) == 2
    wait_until(lambda: srv.sending == 0, seconds=5)  # closed once their time is up
    for sock in idle:
        sock.close()


def test_a_full_server_answers_503_at_once(serve, small):
    explorer, m = small
    srv = serve(workers=1, queued=1, max_connections=3)
    body = json.dumps({"map": m}).encode()
    waiting = []
    with explorer._lock:  # the worker is busy with the first request, the second waits
        for _ in range(2):
            waiting.append(socket.create_connection(srv.server_address[:2], timeout=10))
            waiting[-1].sendall(head(srv, "POST", "/api/plan", len(body)) + body)
        wait_until(lambda: srv.in_flight == 2)
        t0 = time.perf_counter()
        status, headers, out = exchange(srv, head(srv, "POST", "/api/plan", len(body)) + body)
        assert status == 503 and headers["retry-after"] == "1" and "try again" in json.loads(out)["error"]
        assert time.perf_counter() - t0 < 1
    assert [answer(sock)[0] for sock in waiting] == [200, 200]
    stalled = [socket.create_connection(srv.server_address[:2], timeout=10) for _ in range(3)]
    wait_until(lambda: srv.receiving == 3)
    status, headers, out = exchange(srv, head(srv, "GET", "/api/info"))
    assert status == 503 and headers["retry-after"] == "1" and "holds 3 connections" in json.loads(out)["error"]
    for sock in stalled:
        sock.close()
    wait_until(lambda: srv.receiving == 0)
    assert exchange(srv, head(srv, "GET", "/api/info"))[0] == 200


def test_a_fault_of_the_server_is_a_500_and_one_line(serve, small, monkeypatch, capfd):
    explorer, m = small

    def broken(payload):
        raise RuntimeError("the model\nbroke")

    monkeypatch.setattr(explorer, "plan", broken)
    srv = serve()
    body = json.dumps({"map": m}).encode()
    status, _, out = exchange(srv, head(srv, "POST", "/api/plan", len(body)) + body)
    assert status == 500
    assert json.loads(out)["error"] == "the server failed on this request (RuntimeError: the model broke)"
    assert capfd.readouterr().err == "gridnav explore: POST /api/plan failed: RuntimeError: the model broke\n"
