"""What a user is told (issue 19 point 6, issue 15 point 5): a meshcat page on a non-loopback
``--host`` warns who can reach it and what they can do there (``qfb run --meshcat`` and
``qfb live``, whose page also steers the run); a bad choice on the command line is one line
naming the flag and the allowed values, not the whole usage."""

from __future__ import annotations

import argparse

import pytest

from qfb_drake.apps import cli, live
from qfb_drake.output.replay import exposure_warning, is_loopback


@pytest.mark.parametrize("host", ["localhost", "127.0.0.1", "127.0.0.2", "::1"])
def test_loopback_hosts_give_no_warning(host):
    assert is_loopback(host)
    assert exposure_warning(host, "http://localhost:7000", controls=True) is None


def test_every_interface_warns_who_and_what():
    watch = exposure_warning("0.0.0.0", "http://0.0.0.0:7003", controls=False)
    steer = exposure_warning("0.0.0.0", "http://0.0.0.0:7003", controls=True)
    for text in (watch, steer):
        assert "every network interface" in text and "port 7003" in text and "no password" in text
    assert "watch the run" in watch and "Stop" not in watch
    assert "the gains" in steer and "press Stop" in steer
    assert not is_loopback("0.0.0.0") and not is_loopback("192.0.2.7")


def test_qfb_run_meshcat_on_every_interface_warns(tmp_path, capsys):
    assert cli.main(["--out", str(tmp_path / "run"), "--meshcat", "--host", "0.0.0.0", "--duration", "0.05",
                     "--realtime-rate", "0", "--no-replay", "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "warning: meshcat listens on every network interface" in err and "watch the run" in err


def test_qfb_live_on_every_interface_warns_that_anyone_can_steer(monkeypatch, capsys):
    def refuse(config, meshcat):  # stop after the server started: no view needed to see the warning
        raise ValueError("stop here")

    monkeypatch.setattr(live, "LiveView", refuse)
    assert live.main(["--host", "0.0.0.0", "--arm", "free_hand"]) == 2
    err = capsys.readouterr().err
    assert "every network interface" in err and "press Stop" in err and "stop here" in err


def test_a_bad_choice_is_one_line_naming_the_flag_and_the_choices(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["--law", "rat"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "usage:" not in err
    assert "--law" in err and "'rat'" in err and "'rate'" in err and "'acceleration'" in err


def test_the_sweep_command_errors_are_one_line_too(capsys):
    from qfb_drake.apps import sweep

    with pytest.raises(SystemExit):
        sweep.main(["export", "x.sqlite", "--status", "finished"])
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--status" in err and "'done'" in err
    assert isinstance(cli.build_parser("sweep"), argparse.ArgumentParser)


@pytest.mark.parametrize("flags, message", [
    (["--port", "22"], "meshcat port must be 1024..65535 (or 0 for any free port); got 22"),
    (["--port", "99999"], "meshcat port must be 1024..65535 (or 0 for any free port); got 99999"),
    (["--host", "no such host"], "meshcat could not listen on no such host (ports from 7000)"),
])
def test_a_meshcat_address_it_cannot_listen_on_is_one_line_naming_it(flags, message, tmp_path, capsys):
    """Drake aborts on a privileged port with a C++ assertion, silently takes another for one
    past 65535 and raises a bare RuntimeError for a bad host (a hostile-input audit)."""
    code = cli.main(["run", "--meshcat", *flags, "--duration", "0.01", "--no-replay", "--quiet",
                     "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and message in err and "Traceback" not in err and "Failure at" not in err, err
