import json
import subprocess
import sys


def _run(*args):
    return subprocess.run([sys.executable, "-m", "thermopt_core.cli", *args], capture_output=True, text=True)


def test_robot_json():
    r = _run("robot", "--json", "--payload-kg", "6")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["payload_kg"] == 6.0 and len(info["joints"]) == 6


def test_bad_payload_exits_2_naming_the_field():
    r = _run("robot", "--payload-kg", "-3")
    assert r.returncode == 2
    assert "payload.mass" in r.stderr and "Traceback" not in r.stderr


def test_unknown_command_exits_2():
    assert _run("nonsense").returncode == 2
