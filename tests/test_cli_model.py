"""`flexdrake model ...` and the README's demo, through their real entry points."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from flexdrake.cli import main

REPO = Path(__file__).resolve().parents[1]


def test_model_info_json(capsys):
    assert main(["model", "info", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data) >= {"joints", "arm_length_m", "tcp_at_zero_m"}
    by_name = {j["name"]: j for j in data["joints"]}
    arm0 = by_name["arm0"]
    assert arm0["type"] == "universal" and arm0["positions"] == ["arm0_qx", "arm0_qy"]
    assert arm0["upper"] == pytest.approx([math.radians(22.5)] * 2)
    assert arm0["rate"] == pytest.approx([math.radians(10)] * 2)
    assert by_name["crawler"]["lower"] == [None, None, None]
    assert by_name["swing3"]["part"] == ["swing3"]
    for j in data["joints"]:
        for key in ("lower", "upper", "rate", "part"):
            assert len(j[key]) == len(j["positions"])
    assert data["arm_length_m"] == pytest.approx(1.9)
    assert data["tcp_at_zero_m"] == pytest.approx([3.21, 0.0, 1.95])


def test_model_info_text_and_bad_spec(capsys, tmp_path):
    assert main(["model", "info"]) == 0
    out = capsys.readouterr().out
    assert "arm0_qx" in out and "tcp at q = 0" in out
    bad = tmp_path / "s.yaml"
    bad.write_text("arm: {joints_per_set: 0}\n")
    assert main(["model", "info", "--spec", str(bad)]) == 2
    assert "arm.joints_per_set" in capsys.readouterr().err


def test_model_export_writes_both_files(tmp_path):
    assert main(["model", "export", "--out-dir", str(tmp_path)]) == 0
    assert (tmp_path / "flexarm.sdf").read_text() == (REPO / "models/flexarm.sdf").read_text()
    assert (tmp_path / "flexarm.urdf").is_file()


def test_model_show_serves_sliders_briefly():
    assert main(["model", "show", "--duration", "0.2"]) == 0


def test_console_script_is_installed():
    out = subprocess.run(
        [sys.executable, "-m", "flexdrake", "--help"], capture_output=True, text=True, check=True
    ).stdout
    assert "model" in out
