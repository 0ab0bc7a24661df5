"""``gridnav explore``'s JSON API against a few hundred hostile bodies (a seeded generator, so every run sends the
same ones): wrong types, huge ints, NaN, deep nesting, missing and unknown fields, cells off the map, bytes that are
not UTF-8, empty bodies, lying headers. Every answer must be a whole HTTP answer under 500 (a 4xx saying in one line
what was wrong), the server must go on serving, and the terminal must show no traceback."""

from __future__ import annotations

import copy
import json
import random
import re
import socket
import threading
import time

import pytest

from gridnav.explore.model import ATTACKS, OVERLAYS, Explorer
from gridnav.explore.server import make_server

#: Requests sent: kept to a few seconds on two cores.
CASES = 400

ENDPOINTS = ("/api/plan", "/api/overlay", "/api/attack", "/api/npz", "/api/cancel")

#: Values a field may be given instead of its own.
ODD = [None, True, False, 0, -1, 1, 3, 7, 8, 2**31, 2**63, 10**30, -10**30, 1.5, -0.0, 1e308, float("nan"),
       float("inf"), float("-inf"), "", "x", "0", "\ud800", "\x00", [], {}, [1], [1, 2], [1, 2, 3], [[1, 2]],
       [True, False], ["1", "2"], [1.0, 2.0], [None, None], {"a": 1}, [[[[[]]]]], list(range(100))]


@pytest.fixture(scope="module")
def server():
    explorer = Explorer(8, "vin")  # the cheapest victim: the shipped 8x8 VIN
    srv = make_server(explorer, "127.0.0.1", 0, request_timeout=0.5)
    thread = threading.Thread(target=srv.serve_forever, daemon=True)
    thread.start()
    yield srv, thread, [explorer.map("generated", seed) for seed in range(5)]
    srv.shutdown()
    srv.server_close()
    thread.join(5)


def _nested(depth: int) -> object:
    value: object = 1
    for i in range(depth):
        value = [value] if i % 2 else {"map": value}
    return value


def _grid(rng: random.Random, m: dict) -> object:
    """``m``'s obstacle grid gone wrong one way."""
    grid = copy.deepcopy(m["obstacles"])
    way = rng.randrange(9)
    if way == 0:
        return grid[:-1]  # a row short
    if way == 1:
        grid[3] = grid[3][:5]  # ragged
        return grid
    if way == 2:
        grid[rng.randrange(8)][rng.randrange(8)] = rng.choice([2, -1, 0.5, "1", None, [1], 10**40, float("nan")])
        return grid
    if way == 3:
        grid[0][3] = 0  # a hole in the border
        return grid
    if way == 4:
        return [[1] * 8 for _ in range(8)]  # start and goal on obstacles
    if way == 5:
        return [[[v] for v in row] for row in grid]  # one level too deep
    if way == 6:
        return [[1] * 28 for _ in range(28)]  # another size
    if way == 7:
        return [[True if v else False for v in row] for row in grid]  # booleans: allowed
    return [[0] * 8 for _ in range(8)]  # no border at all


def _payload(rng: random.Random, maps: list[dict], path: str) -> object:
    """A request body for ``path``: mostly right, with one to three things wrong (or nothing, now and then)."""
    original = rng.choice(maps)
    m = copy.deepcopy(original)
    payload: dict = {"map": m}
    if path == "/api/plan" and rng.random() < 0.5:
        payload["toggle"] = [rng.randrange(-2, 10), rng.randrange(-2, 10)]
    if path == "/api/overlay":
        payload.update(kind=rng.choice(OVERLAYS), k=rng.randrange(1, 8))
    if path == "/api/attack":
        payload.update(strategy=rng.choice(ATTACKS), n=rng.randrange(1, 4), k=rng.randrange(1, 6),
                       seed=rng.randrange(100))
    if path in ("/api/overlay", "/api/attack", "/api/cancel") and rng.random() < 0.5:
        payload["job"] = f"job-{rng.randrange(1000)}"
    for _ in range(rng.choice([0, 1, 1, 2, 3])):
        way = rng.randrange(8)
        keys = ["obstacles", "start", "goal", "base"]
        if way == 0:
            m[rng.choice(keys)] = rng.choice(ODD)
        elif way == 1:
            m.pop(rng.choice(keys), None)
        elif way == 2:
            m[rng.choice(["obstacles", "base"])] = _grid(rng, original)
        elif way == 3:
            m[rng.choice(["start", "goal"])] = [rng.choice([-1, 0, 7, 8, 99, 2**64, 1.0, True]), rng.randrange(8)]
        elif way == 4:
            payload[rng.choice(["toggle", "kind", "k", "strategy", "n", "seed", "job"])] = rng.choice(ODD)
        elif way == 5:
            payload[rng.choice(["extra", "", "map2", "__proto__"])] = rng.choice(ODD)  # unknown fields
        elif way == 6:
            m["goal"] = copy.deepcopy(m.get("start"))  # the start and the goal the same
        else:
            payload["map"] = rng.choice(ODD)
    if rng.random() < 0.05:
        return rng.choice(ODD)  # not an object at all
    return payload


def _raw_body(rng: random.Random) -> bytes:
    """A body that is not a request's JSON: not JSON, not UTF-8, too deep, empty."""
    return rng.choice([
        b"", b"null", b"[]", b"{}", b"{", b'{"map": ', b"\xff\xfe\x00\x01", b"\xef\xbb\xbf{}", b"\x00", b"\x80abc",
        b'{"map": {"obstacles": "\xff"}}', b"1" * 5000, b"[" * 100_000 + b"]" * 100_000, b"{}" * 1000,
        b'{"k": NaN, "map": Infinity}', b'{"map": -Infinity}', b"1e999", b'"\\ud800"', b'{"a":' * 70 + b"1" + b"}" * 70,
        json.dumps(_nested(200)).encode(), json.dumps(_nested(63)).encode(),
        bytes(rng.randrange(256) for _ in range(64)),
    ])


def _request(rng: random.Random, srv, maps: list[dict]) -> bytes:
    """The whole request bytes of one case, headers included (some of them lying)."""
    path = rng.choice(ENDPOINTS)
    body = _raw_body(rng) if rng.random() < 0.25 else json.dumps(_payload(rng, maps, path)).encode()
    host, port = srv.server_address[:2]
    headers = [f"Host: {host}:{port}"]
    way = rng.random()
    if way < 0.9:
        headers += ["Content-Type: application/json", f"Content-Length: {len(body)}"]
    else:
        headers += rng.choice([
            ["Content-Type: text/plain", f"Content-Length: {len(body)}"],
            ["Content-Type: application/json"],  # no length
            ["Content-Type: application/json", "Content-Length: -1"],
            ["Content-Type: application/json", "Content-Length: 99999999999999999999999"],
            ["Content-Type: application/json", f"Content-Length: {max(0, len(body) - 3)}"],  # too short
            ["Content-Type: application/json", f"Content-Length: {len(body) + 10}"],  # never all there
            ["Content-Type: application/json", "Transfer-Encoding: chunked"],
            ["Content-Type: application/json", f"Content-Length: {len(body)}", f"Content-Length: {len(body) + 1}"],
        ])
    return (f"POST {path} HTTP/1.1\r\n" + "\r\n".join(headers) + "\r\n\r\n").encode() + body


def _answer(srv, data: bytes) -> tuple[int, dict[str, str], bytes]:
    sock = socket.create_connection(srv.server_address[:2], timeout=20)
    try:
        sock.sendall(data)
    except (BrokenPipeError, ConnectionResetError):  # refused before the whole body was sent: the answer is there
        pass
    raw = b""
    while chunk := sock.recv(65536):
        raw += chunk
    sock.close()
    top, sep, body = raw.partition(b"\r\n\r\n")
    lines = top.decode("latin-1").split("\r\n")
    assert sep and re.fullmatch(r"HTTP/1\.[01] \d{3} .+", lines[0]), (data[:300], raw[:300])
    headers = {k.strip().lower(): v.strip() for k, _, v in (line.partition(":") for line in lines[1:])}
    assert int(headers["content-length"]) == len(body), (data[:300], raw[:300])
    return int(lines[0].split()[1]), headers, body


def test_hostile_bodies_get_clear_4xx_answers_and_no_traceback(server, capfd):
    srv, thread, maps = server
    rng = random.Random(43)
    statuses: dict[int, int] = {}
    t0 = time.perf_counter()
    for _ in range(CASES):
        data = _request(rng, srv, maps)
        status, headers, body = _answer(srv, data)
        statuses[status] = statuses.get(status, 0) + 1
        assert status < 500, (status, data[:300], body[:300])
        if status >= 400:
            error = json.loads(body)["error"]
            assert isinstance(error, str) and error and "\n" not in error, (data[:300], body[:300])
        elif "json" in headers["content-type"]:
            json.loads(body)
        else:
            assert body[:2] == b"PK"  # /api/npz: an .npz is a zip
        assert thread.is_alive()
    elapsed = time.perf_counter() - t0
    with capfd.disabled():
        print(f"\n{CASES} hostile requests in {elapsed:.1f} s: statuses {dict(sorted(statuses.items()))}")
    assert statuses.get(200, 0) > 20 and statuses.get(400, 0) > 100  # both the happy and the refusing paths ran
    assert {408, 411, 413} <= set(statuses)  # and the lying headers
    deadline = time.monotonic() + 5  # a worker counts its request done just after it closed the connection
    while srv.in_flight or srv.receiving:
        assert time.monotonic() < deadline, (srv.in_flight, srv.receiving)
        time.sleep(0.01)
    err = capfd.readouterr().err
    assert "Traceback" not in err and err == "", err
