"""What a new user meets on the command line (issue 26 §2): each command's --help ends with its
own exit codes, a mistyped method is answered with what is expected and the nearest method,
-q is quiet, Python warnings become one line in the command's voice."""

from __future__ import annotations

import re

import pytest

from fcsitl.cli.main import COMMANDS, build_parser


def _help(cmd: str) -> str:
    p = build_parser(full=[cmd])
    sub = next(a for a in p._actions if a.dest == "command")
    return sub.choices[cmd].format_help()


@pytest.mark.parametrize("cmd", COMMANDS)
def test_every_help_ends_with_its_own_exit_codes(cmd):
    text = _help(cmd)
    assert text.count("exit codes:") == 1, cmd  # listed once (keygen listed them twice)
    block = text[text.index("exit codes:") :]
    codes = [int(c) for c in re.findall(r"^  (\d+)\s", block, flags=re.M)]
    assert codes and 2 in codes and 130 in codes, (cmd, codes)
    assert codes == sorted(codes)
    # nothing after the block but its own lines: it ends the help
    assert all(line.startswith("  ") or not line.strip() for line in block.splitlines()[1:]), cmd
    if cmd != "sitl":  # another command's meaning ("sitl: the flight ran") is not explained here
        assert "sitl" not in block.replace("fcsitl", ""), (cmd, block)


def test_own_codes_name_what_the_command_does():
    assert "1    refused, nothing written: the reduced loop loses robust stability" in _help("reduce")
    assert "--resume finishes one" in _help("campaign")  # (--out on a finished campaign: 2)
    assert "1    a C self-test failed" in _help("export")
    assert re.search(r"^  1\s", _help("design").split("exit codes:")[1], flags=re.M) is None  # design has no 1


@pytest.mark.parametrize(
    ("given", "hint"), [("hinff", "did you mean hinf?"), ("hinf,lsdpp", "did you mean lsdp?"), ("zzz", "")]
)
def test_a_mistyped_method_says_what_is_expected(capsys, given, hint):
    from fcsitl.cli.main import main

    assert main(["campaign", "--controllers", given, "-q"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is neither a method name (hinf, lsdp, mu, di) nor a file" in err
    assert hint in err and ("did you mean" in err) == bool(hint)


def test_a_mistyped_method_in_a_campaign_file_suggests_too(tmp_path):
    from fcsitl.campaign.params import CampaignError
    from fcsitl.campaign.spec import load_campaign

    f = tmp_path / "c.toml"
    f.write_text('[controllers]\nmine = "lsdpp"\n')
    with pytest.raises(CampaignError, match="did you mean lsdp"):
        load_campaign(f).load()


@pytest.mark.slow
def test_quiet_design_prints_no_gamma_table(tmp_path, capsys):
    from fcsitl.cli.main import main

    args = ["design", "--method", "hinf", "--axis", "pitch", "--no-analysis", "-o", str(tmp_path / "h.json")]
    assert main([*args, "-q"]) == 0
    cap = capsys.readouterr()
    assert "GAMMA" not in cap.out and cap.err == ""
    assert "hinf pitch: order 4" in cap.out  # the result itself is still printed
    assert main(args) == 0
    assert "GAMMA" in capsys.readouterr().out  # without -q the table is there


def test_sitl_out_on_a_finished_run_is_refused_unless_forced(tmp_path):
    import json
    import os

    from fcsitl.sitl import outputs
    from fcsitl.sitl.options import SitlError

    out = tmp_path / "run"
    out.mkdir()
    (out / "summary.json").write_text(json.dumps({"state": "done"}))
    with pytest.raises(SitlError, match=r"a finished run is there \(summary.json state 'done'\).*--force"):
        outputs.lock_folder(out)
    os.close(outputs.lock_folder(out, force=True))
    (out / "summary.json").write_text(json.dumps({"state": "running"}))  # a run that died mid-flight: not finished
    os.close(outputs.lock_folder(out))


def test_campaign_out_on_a_finished_campaign_is_refused_unless_forced(tmp_path, capsys):
    from fcsitl.cli.campaign import CAMPAIGN_ENTRIES, clear_campaign
    from fcsitl.cli.main import main

    out = tmp_path / "camp"
    (out / "results" / "hinf").mkdir(parents=True)
    (out / "campaign.json").write_text("{}")
    assert main(["campaign", "--out", str(out), "-q"]) == 2
    assert "a campaign is already there; finish it with --resume" in capsys.readouterr().err
    (out / "summary.json").write_text("{}")
    assert main(["campaign", "--out", str(out), "-q"]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert (
        line
        == f"fcsitl campaign: error: --out {out}: a finished campaign is there (nothing left for --resume); choose another folder, or --force to replace it"
    )
    (out / "notes.txt").write_text("mine")  # --force removes the campaign's own entries, nothing else
    clear_campaign(out)
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    assert "results" in CAMPAIGN_ENTRIES


def test_python_warnings_become_one_line_in_the_commands_voice_once(capsys):
    import warnings

    from fcsitl.cli._common import warnings_as_lines

    with warnings_as_lines("campaign") as seen:
        for _ in range(3):
            warnings.warn("kept 1 pole(s) beyond the Nyquist frequency\n 1257 rad/s", UserWarning, stacklevel=1)
    err = capsys.readouterr().err
    assert err == "fcsitl campaign: warning: kept 1 pole(s) beyond the Nyquist frequency 1257 rad/s\n"
    assert seen == ["kept 1 pole(s) beyond the Nyquist frequency 1257 rad/s"]
    assert "UserWarning" not in err and ".py:" not in err


def test_each_shipped_scenario_is_named_as_scenario_takes_it():
    """One name per thing: the default scenario is 'default' (it was 'thesis', the name of another)."""
    from fcsitl.scenario import SHIPPED, load_scenario

    for name in SHIPPED:
        assert load_scenario(name).name == name
