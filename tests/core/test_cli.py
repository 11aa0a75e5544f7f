import json
import subprocess
import sys

import pytest


def _run(*args):
    return subprocess.run([sys.executable, "-m", "thermopt_core.cli", *args], capture_output=True, text=True)


def test_robot_json():
    r = _run("robot", "--json", "--payload-kg", "6")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["payload_kg"] == 6.0 and len(info["joints"]) == 6


@pytest.mark.parametrize("value", ["-3", "1e6", "nan"])
def test_bad_payload_exits_2_naming_the_field(value):
    r = _run("robot", "--payload-kg", value)
    assert r.returncode == 2
    assert "--payload-kg" in r.stderr and "Traceback" not in r.stderr


def test_unknown_command_exits_2():
    assert _run("nonsense").returncode == 2


def _failing_robot_command(monkeypatch, exc):
    import thermopt_core.cli.robot as robot_cmd

    def run(args):
        raise exc

    monkeypatch.setattr(robot_cmd, "run", run)


def test_an_internal_error_is_one_line_and_exit_1(monkeypatch, capsys):
    from thermopt_core.cli import main

    monkeypatch.delenv("THERMOPT_DEBUG", raising=False)
    _failing_robot_command(monkeypatch, ZeroDivisionError("float division by zero"))
    assert main(["robot"]) == 1
    err = capsys.readouterr().err
    assert "internal error (ZeroDivisionError: float division by zero)" in err and "THERMOPT_DEBUG" in err
    assert "Traceback" not in err
    monkeypatch.setenv("THERMOPT_DEBUG", "1")  # the developer's way back to the traceback
    with pytest.raises(ZeroDivisionError):
        main(["robot"])


def test_a_file_the_system_refuses_names_the_file(monkeypatch, capsys):
    from thermopt_core.cli import main

    monkeypatch.delenv("THERMOPT_DEBUG", raising=False)
    _failing_robot_command(monkeypatch, OSError(28, "No space left on device", "/data/out.json"))
    assert main(["robot"]) == 1
    assert "error: /data/out.json: No space left on device" in capsys.readouterr().err


def test_a_reader_that_closes_the_pipe_ends_quietly():
    # ``thermopt simulate ... | head -1`` once head has left: every write meets a closed pipe. No
    # error message, and the exit status a process killed by SIGPIPE has.
    import os

    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "thermopt_core.cli", "simulate", "--task", "simple", "--cycles", "1"],
            stdout=write_end,
            stderr=subprocess.PIPE,
            text=True,
            timeout=120,
        )
    finally:
        os.close(write_end)
    assert proc.returncode == 141, proc.stderr
    assert proc.stderr == ""
