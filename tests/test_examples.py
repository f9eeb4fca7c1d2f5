"""Every shipped example YAML gets a smoke test: examples/<name>.yaml runs examples/<name>.py."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((REPO / "examples").glob("*.yaml"))


def test_there_are_examples():
    assert any(p.stem == "demo" for p in EXAMPLES)


@pytest.mark.parametrize("yaml_path", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_runs(yaml_path, tmp_path):
    script = yaml_path.with_suffix(".py")
    assert script.is_file(), f"{yaml_path.name} has no {script.name}"
    r = subprocess.run(
        [sys.executable, str(script), "--config", str(yaml_path), "--out-dir", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=REPO,
    )
    # exit code 1: the example ran but a result is not ok (e.g. the demo's motion collides)
    assert r.returncode in (0, 1), r.stdout[-2000:] + r.stderr[-4000:]
    outputs = list(tmp_path.iterdir())
    assert outputs, "the example wrote nothing"
    for p in outputs:
        if p.suffix == ".json":
            json.loads(p.read_text())
        if p.suffix == ".html":
            assert "<html" in p.read_text()[:2000].lower()
    if yaml_path.stem == "demo":
        check_demo(tmp_path, r.returncode)


def check_demo(out, returncode):
    """The README's main job: it reaches its target and checks it truthfully."""
    summary = json.loads((out / "demo.json").read_text())
    assert len((out / "demo.html").read_text()) > 10_000
    assert summary["ik"]["status"] in ("ok", "solved")
    assert summary["tcp_at_reach_m"] == pytest.approx([-1.0, -1.6, 0.25], abs=1e-3)
    assert summary["mesh"]["faces"] > 1000
    col = summary["collision"]
    # The fast check is conservative: whatever the exact verifier finds, it finds too.
    if col["verify"]["status"] != "ok":
        assert col["check"]["status"] != "ok"
    assert col["check"]["env_clearance_m"] <= col["verify"]["env_clearance_m"] + 1e-9
    assert col["path"]["status"] in ("ok", "colliding") and col["path"]["n_checked"] > 10
    # the exit code follows the verdicts: 1 when the motion (or the posture) is not free
    all_ok = col["check"]["status"] == "ok" and col["path"]["status"] == "ok"
    assert returncode == (0 if all_ok else 1)
