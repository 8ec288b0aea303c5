"""`hil completion bash|zsh|tcsh`: a completion script generated from the parser (shtab)."""

from __future__ import annotations

import argparse
import shutil
import subprocess

import pytest

from hil.cli import COMPLETION_SHELLS, build_parser, main


def _subcommands() -> list[str]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sorted(sub.choices)


def test_bash_script_names_every_subcommand(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["completion", "bash"]) == 0
    script = capsys.readouterr().out
    commands = _subcommands()
    assert {"sim", "analyze", "bench", "campaign", "completion"} <= set(commands)
    listed = next(line for line in script.splitlines() if line.startswith("_shtab_hil_subparsers="))
    assert sorted(listed.split("=(", 1)[1].rstrip(")").split()) == commands
    for command in commands:  # each with its own options (shtab writes "warm-up" as warm_up)
        assert f"_shtab_hil_{command.replace('-', '_')}_option_strings=" in script
    assert "_shtab_hil_sim___controller_choices=(adaptive pd lqr)" in script
    assert "_shtab_hil_analyze_pos_0_COMPGEN=_shtab_compgen_files" in script  # LOG: file names


@pytest.mark.skipif(shutil.which("bash") is None, reason="no bash on this machine")
def test_bash_loads_the_script(capsys: pytest.CaptureFixture[str]) -> None:
    main(["completion", "bash"])
    script = capsys.readouterr().out
    proc = subprocess.run(
        ["bash", "-c", 'eval "$1" && complete -p hil', "_", script],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert "hil" in proc.stdout


@pytest.mark.parametrize("shell", COMPLETION_SHELLS)
def test_every_shell_gets_a_script(shell: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["completion", shell]) == 0
    assert "sim" in capsys.readouterr().out


def test_unknown_shell_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["completion", "fish"])
    assert exc.value.code == 2
    assert "invalid choice" in capsys.readouterr().err
