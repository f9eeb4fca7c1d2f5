"""``flexdrake mirror``: a recorded stream sent to 127.0.0.1 at 50 Hz (a bounded loop), with
bad datagrams mixed in; the states are recorded exactly, bad ones counted by reason, the
clearance warning logged, and the latency from receipt to the Meshcat update measured."""

import json
import logging
import math
import socket
import threading
import time

import numpy as np
import pytest

from flexdrake.errors import InputError
from flexdrake.viz.mirror import BadDatagram, parse_address, parse_state


@pytest.fixture(scope="module")
def floor(tmp_path_factory):
    import trimesh

    box = trimesh.creation.box([6, 6, 0.02])
    box.apply_translation([0, 0, -0.01])
    path = tmp_path_factory.mktemp("room") / "floor.stl"
    box.export(path)
    return path


def test_parse_state():
    index = {"swing1": 4, "swing2": 5}
    assert parse_state(b'{"t": 1.5, "q": {"swing1": 0.1}}', index) == (1.5, {4: 0.1})
    assert parse_state('{"q": {"swing2": -1}}', index) == (None, {5: -1.0})
    for data, reason in [
        (b"\xff\xfe", "not_json"),
        (b"hello", "not_json"),
        (b"[1, 2]", "not_object"),
        (b'{"t": 1}', "no_q"),
        (b'{"q": {"swingX": 0}}', "unknown_name"),
        (b'{"q": {"swing1": "a"}}', "not_number"),
        (b'{"q": {"swing1": true}}', "not_number"),
        (b'{"q": {"swing1": NaN}}', "non_finite"),
        (b'{"q": {"swing1": Infinity}}', "non_finite"),
        (b'{"t": NaN, "q": {"swing1": 0}}', "non_finite"),
    ]:
        with pytest.raises(BadDatagram) as exc:
            parse_state(data, index)
        assert exc.value.reason == reason, data
    assert parse_address("127.0.0.1:9870") == ("127.0.0.1", 9870)
    for bad in ("9870", "host:", ":1", "h:70000"):
        with pytest.raises(InputError, match="HOST:PORT"):
            parse_address(bad)


@pytest.mark.slow
def test_mirror_stream(floor, tmp_path, caplog):
    from flexdrake.cli.mirror import MirrorConfig, run

    n, bad_every = 200, 40
    # the recorded stream: swing1 sweeps, then the arm folds into the column (a self
    # clearance of ~9 mm, below the 20 mm margin) for the last 20 states
    states = []
    for k in range(n):
        q = {"swing1": 0.3 * math.sin(k / 30), "swing2": -0.5 if k < n - 20 else 0.5}
        states.append({"t": round(k * 0.02, 6), "q": q})
    addr, ready = {}, threading.Event()
    out = {}
    record = tmp_path / "rec.csv"
    cfg = MirrorConfig(
        listen="127.0.0.1:0",
        record=str(record),
        environment=[str(floor)],
        duration_s=30.0,
        max_states=n,
    )

    def target():
        out["res"] = run(config=cfg, on_ready=lambda a, m: (addr.update(a=a), ready.set()))

    caplog.set_level(logging.WARNING, logger="flexdrake.mirror")
    th = threading.Thread(target=target)
    th.start()
    assert ready.wait(120)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    n_bad = 0
    t0 = time.perf_counter()
    for k, s in enumerate(states):  # 50 Hz, bounded
        sock.sendto(json.dumps(s).encode(), addr["a"])
        if k % bad_every == 3:
            for junk in (b"not json", b'{"q": {"nope": 1}}', b'{"q": {"swing1": NaN}}'):
                sock.sendto(junk, addr["a"])
                n_bad += 1
        while time.perf_counter() < t0 + (k + 1) / 50.0:
            time.sleep(0.0005)
    th.join(60)
    sock.close()
    assert not th.is_alive()
    res = out["res"]
    assert res.states == n
    assert res.datagrams == n + n_bad
    assert res.bad == {"not_json": n_bad // 3, "unknown_name": n_bad // 3, "non_finite": n_bad // 3}
    # every state recorded, in order, to the CSV's 9 digits
    rec = np.loadtxt(record, delimiter=",", skiprows=1)
    header = record.read_text().splitlines()[0].split(",")
    assert rec.shape == (n, len(header))
    np.testing.assert_allclose(rec[:, 0], [s["t"] for s in states], atol=1e-9)
    i1, i2 = header.index("swing1"), header.index("swing2")
    np.testing.assert_allclose(rec[:, i1], [s["q"]["swing1"] for s in states], atol=1e-8)
    np.testing.assert_allclose(rec[:, i2], [s["q"]["swing2"] for s in states], atol=1e-8)
    # the fold was seen and warned about once (entering the state), with the parts named
    assert res.warnings == 1 and str(res.status) == "colliding"
    assert res.min_clearance_m < 0.02
    warn = [r.getMessage() for r in caplog.records if r.name == "flexdrake.mirror"]
    assert len(warn) == 1 and "column" in warn[0] and "margin" in warn[0]
    # The latency itself is a speed figure (benchmarks/viz.py prints it beside a peer); a
    # loaded 2-core machine stretches it. What holds under any load: the mirror draws the
    # latest state and drops those a draw overtook, so it never falls behind. A mirror that
    # drew every state while they came faster than it draws would see its latency grow
    # through the run by its overrun per state (200 states x 5 ms = 1 s at the end); the
    # factor 4 and 50 ms leave room for the load changing during the 4 s of the stream.
    lat = np.array(res.latencies_ms)
    assert 1 <= res.drawn <= res.states and len(lat) == res.drawn
    k = max(len(lat) // 4, 1)
    assert np.median(lat[-k:]) <= 4 * np.median(lat[:k]) + 50.0, lat
